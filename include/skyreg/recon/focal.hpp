#pragma once
// Focal length from a camera-frame point map (Sec. 3.2 of the paper): the pixel grid must equal
// f * (x/z, y/z) + principal point.
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace skyreg::recon {

// A point map in the camera frame: width*height points, row-major, pixel (u, v) at integer
// positions; confidences optional (empty = all 1). Non-finite points are ignored.
struct PointMapView {
  int width = 0, height = 0;
  const float* xyz = nullptr;         // 3 floats per pixel
  const float* confidence = nullptr;  // 1 float per pixel, or null
};

// DUSt3R's estimate_focal_knowing_depth(focal_mode='weiszfeld'): L2 closed form, then 10 IRLS
// steps with weights 1/max(residual, 1e-8), clipped to [min, max] * max(H, W) / (2 tan 30 deg).
// Reproduces the reference implementation (principal point given, normally (W/2, H/2)).
double focal_weiszfeld(const PointMapView& p, const Eigen::Vector2d& principal_point, double min_factor = 0.0,
                       double max_factor = 1e30);

// The same reference's focal_mode='median': the median of the per-pixel votes u z / x and v z / y.
double focal_median(const PointMapView& p, const Eigen::Vector2d& principal_point);

struct FocalEstimate {
  double focal = 0;
  size_t inliers = 0, used = 0;  // of the (at most ~20k, evenly sampled) pixels: kept in the end / usable
  double residual_px = 0;        // median reprojection residual of the inliers
};
// The robust default: starts from the vote median, then confidence-weighted least squares on the
// pixels whose residual is within 3 robust standard deviations (MAD), a few rounds. Unlike the
// Weiszfeld estimate it does not collapse when a fifth of the points are outliers.
FocalEstimate focal_robust(const PointMapView& p, const Eigen::Vector2d& principal_point, int iterations = 8);

}  // namespace skyreg::recon
