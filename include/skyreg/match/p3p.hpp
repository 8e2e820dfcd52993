#pragma once
// P3P: the camera poses that put three known 3D points on the rays of their pixels, by Kneip,
// Scaramuzza and Siegwart's solver (CVPR 2011) from OpenGV. OpenCV's solveP3P solves the same in
// 17 us per call, most of it spent converting its arrays, undistorting the pixels and making
// rotation vectors; OpenGV's takes 2 us. pnp-dem solves 10^5-10^6 triples per view (RANSAC at 24
// focals, the third round's upright hypotheses), so that was a third of a failing view's time.
// On random drone-like triples it finds the true pose every time and 92% of AP3P's other exact
// solutions (tests/match/test_p3p.cpp).
#include <array>
#include <vector>

#include <opencv2/core.hpp>

namespace skyreg::match {

struct P3PPose {
  cv::Matx33d R;  // world to camera: x_camera = R X + t
  cv::Vec3d t;
};

// The points of a pool with the rays of their pixels at one focal (principal point cx, cy, square
// pixels, no distortion), ready for triples of them.
class P3PSolver {
 public:
  P3PSolver(const std::vector<cv::Point3d>& points, const std::vector<cv::Point2d>& pixels, double f, double cx,
            double cy);
  // The poses of the triple (a, b, c) of distinct indices into the pool, up to four; fewer, or none,
  // for a degenerate triple (collinear points, coincident rays). Each puts the three points in front
  // of the camera and each point on its ray.
  int solve(size_t a, size_t b, size_t c, std::array<P3PPose, 4>& out) const;
  size_t size() const { return points_.size(); }

 private:
  std::vector<cv::Vec3d> points_, rays_;  // rays: unit bearing vectors
};

}  // namespace skyreg::match
