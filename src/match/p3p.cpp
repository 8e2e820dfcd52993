#include "skyreg/match/p3p.hpp"

#include <cmath>

#include <opengv/absolute_pose/CentralAbsoluteAdapter.hpp>
#include <opengv/absolute_pose/methods.hpp>

#include "skyreg/core/error.hpp"

namespace skyreg::match {

P3PSolver::P3PSolver(const std::vector<cv::Point3d>& points, const std::vector<cv::Point2d>& pixels, double f,
                     double cx, double cy) {
  if (points.size() != pixels.size()) fail("P3P: points and pixels differ in number");
  if (!(f > 0)) fail("P3P: the focal must be positive");
  for (size_t i = 0; i < points.size(); ++i) {
    points_.emplace_back(points[i].x, points[i].y, points[i].z);
    rays_.push_back(cv::normalize(cv::Vec3d((pixels[i].x - cx) / f, (pixels[i].y - cy) / f, 1)));
  }
}

int P3PSolver::solve(size_t a, size_t b, size_t c, std::array<P3PPose, 4>& out) const {
  if (a == b || b == c || a == c || std::max({a, b, c}) >= points_.size()) return 0;
  // A three-point adapter per call: OpenGV's adapters hold references to whole vectors, and these
  // three copies cost less than a tenth of the solve.
  opengv::bearingVectors_t rays(3);
  opengv::points_t points(3);
  const size_t idx[3] = {a, b, c};
  for (int k = 0; k < 3; ++k) {
    rays[size_t(k)] = Eigen::Vector3d(rays_[idx[k]][0], rays_[idx[k]][1], rays_[idx[k]][2]);
    points[size_t(k)] = Eigen::Vector3d(points_[idx[k]][0], points_[idx[k]][1], points_[idx[k]][2]);
  }
  const opengv::absolute_pose::CentralAbsoluteAdapter adapter(rays, points);
  const opengv::transformations_t poses = opengv::absolute_pose::p3p_kneip(adapter, std::vector<int>{0, 1, 2});
  int n = 0;
  for (const opengv::transformation_t& T : poses) {  // camera to world: [R_cw | centre]
    if (n == 4 || !T.allFinite()) continue;
    P3PPose p;
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) p.R(r, k) = T(k, r);  // R_wc = R_cw^T
    const cv::Vec3d centre(T(0, 3), T(1, 3), T(2, 3));
    p.t = -(p.R * centre);
    // p3p_kneip returns a pose for every root of its quartic, complex ones too (their real parts):
    // only poses that put each point on its ray (within 1e-4 rad, 0.1 px at a focal of 1000 px)
    // and in front of the camera are solutions.
    bool on_rays = true;
    for (int k = 0; k < 3 && on_rays; ++k) {
      const cv::Vec3d x = p.R * points_[idx[k]] + p.t;
      on_rays = x[2] > 0 && x.dot(rays_[idx[k]]) > std::cos(1e-4) * cv::norm(x);
    }
    if (on_rays) out[size_t(n++)] = p;
  }
  return n;
}

}  // namespace skyreg::match
