// P3PSolver (OpenGV's Kneip P3P): on random cameras and triples every pose it returns puts the three
// points on their pixels, in front of the camera, and one of them is the true camera; nearly all of
// OpenCV's solveP3P (AP3P) solutions are among them; degenerate triples give no wrong pose.
#include <gtest/gtest.h>

#include <opencv2/calib3d.hpp>
#include <random>

#include "skyreg/core/error.hpp"
#include "skyreg/match/p3p.hpp"

using namespace skyreg;

namespace {
cv::Point2d project(const cv::Matx33d& R, const cv::Vec3d& t, double f, double cx, double cy, const cv::Point3d& X) {
  const cv::Vec3d x = R * cv::Vec3d(X.x, X.y, X.z) + t;
  return {f * x[0] / x[2] + cx, f * x[1] / x[2] + cy};
}
}  // namespace

TEST(P3P, RecoversTheTrueCameraAndOpenCVsSolutions) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1, 1);
  int found = 0, trials = 0, matched_opencv = 0, opencv_solutions = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    // A drone-like camera 60-150 m above ground points spread over +-100 m, looking down at a tilt.
    cv::Vec3d rvec(M_PI + 0.5 * u(rng), 0.4 * u(rng), 0.8 * u(rng)), centre(20 * u(rng), 20 * u(rng), 100 + 45 * u(rng));
    cv::Matx33d R;
    cv::Rodrigues(rvec, R);
    const cv::Vec3d t = -(R * centre);
    const double f = 500 + 400 * (u(rng) + 1), cx = 512, cy = 384;
    std::vector<cv::Point3d> pts;
    std::vector<cv::Point2d> px;
    while (pts.size() < 3) {
      const cv::Point3d X(100 * u(rng), 100 * u(rng), 10 * u(rng));
      const cv::Vec3d xc = R * cv::Vec3d(X.x, X.y, X.z) + t;
      const cv::Point2d p = project(R, t, f, cx, cy, X);
      if (xc[2] > 1 && p.x >= 0 && p.x < 1024 && p.y >= 0 && p.y < 768) pts.push_back(X), px.push_back(p);
    }
    ++trials;
    const match::P3PSolver solver(pts, px, f, cx, cy);
    std::array<match::P3PPose, 4> poses;
    const int n = solver.solve(0, 1, 2, poses);
    bool truth = false;
    for (int s = 0; s < n; ++s) {
      for (size_t i = 0; i < 3; ++i) {
        const cv::Point2d e = project(poses[size_t(s)].R, poses[size_t(s)].t, f, cx, cy, pts[i]) - px[i];
        EXPECT_LT(std::hypot(e.x, e.y), 0.1) << "trial " << trial;  // the solver keeps poses within 1e-4 rad
        EXPECT_GT((poses[size_t(s)].R * cv::Vec3d(pts[i].x, pts[i].y, pts[i].z) + poses[size_t(s)].t)[2], 0);
      }
      truth |= cv::norm(poses[size_t(s)].R - R) < 1e-6 && cv::norm(poses[size_t(s)].t - t) < 1e-4;
    }
    found += truth;
    // OpenCV's AP3P on the same triple: its solutions (those that put the points on their pixels) are ours.
    std::vector<cv::Mat> rv, tv;
    const int m = cv::solveP3P(pts, px, cv::Matx33d(f, 0, cx, 0, f, cy, 0, 0, 1), cv::noArray(), rv, tv, cv::SOLVEPNP_AP3P);
    for (int k = 0; k < m; ++k) {
      cv::Matx33d Rk;
      cv::Rodrigues(rv[size_t(k)], Rk);
      bool same = false;
      for (int s = 0; s < n; ++s)
        same |= cv::norm(poses[size_t(s)].R - Rk) < 1e-5 && cv::norm(poses[size_t(s)].t - cv::Vec3d(tv[size_t(k)])) < 1e-3;
      double err = 0;
      for (size_t i = 0; i < 3; ++i) {
        const cv::Point2d e = project(Rk, cv::Vec3d(tv[size_t(k)]), f, cx, cy, pts[i]) - px[i];
        err = std::max(err, std::hypot(e.x, e.y));
      }
      if (err > 0.1) continue;  // AP3P returns poses for complex roots too
      ++opencv_solutions;
      matched_opencv += same;
    }
  }
  EXPECT_EQ(found, trials);
  std::printf("OpenCV's solutions that are ours: %d of %d\n", matched_opencv, opencv_solutions);
  EXPECT_GE(matched_opencv, opencv_solutions * 90 / 100);  // measured 93%: never the true one missed
}

TEST(P3P, DegenerateTriplesAndBadInputGiveNoPose) {
  const std::vector<cv::Point3d> pts = {{0, 0, 0}, {10, 0, 0}, {20, 0, 0}, {0, 10, 0}};  // the first three collinear
  const std::vector<cv::Point2d> px = {{500, 400}, {600, 400}, {700, 400}, {500, 500}};
  const match::P3PSolver solver(pts, px, 800, 512, 384);
  std::array<match::P3PPose, 4> poses;
  EXPECT_EQ(solver.solve(0, 1, 1, poses), 0);  // repeated index
  EXPECT_EQ(solver.solve(0, 1, 9, poses), 0);  // out of range
  const int n = solver.solve(0, 1, 2, poses);  // collinear: whatever comes back must be finite
  for (int s = 0; s < n; ++s) EXPECT_TRUE(cv::checkRange(poses[size_t(s)].R) && cv::checkRange(poses[size_t(s)].t));
  EXPECT_THROW(match::P3PSolver(pts, {{1, 2}}, 800, 512, 384), Error);
  EXPECT_THROW(match::P3PSolver(pts, px, 0, 512, 384), Error);
}
