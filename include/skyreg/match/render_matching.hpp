#pragma once
// Matching the query against the reference seen from a candidate query camera: the reference
// draped on its own surface (ReferenceSurface) and rendered at the query's size. Near the right
// camera the two images share their viewpoint, so descriptors agree far better than across the
// nadir-to-oblique gap, and every rendered keypoint has an exact 3D point (its ray's hit).
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "skyreg/match/homography.hpp"
#include "skyreg/match/reference_surface.hpp"

namespace skyreg::match {

class RenderMatcher {
 public:
  // The query's own features (no tilts: a rendering from near its camera has its viewpoint).
  RenderMatcher(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o);
  // The same, with the query's untilted features already detected (detect_features with `o`).
  RenderMatcher(Features query, const ReferenceSurface& surface, const MatchOptions& o);

  struct Pass {
    LocalCamera camera;
    Features rendered;
    std::vector<std::vector<cv::DMatch>> knn;  // per query keypoint: its two nearest rendered ones
  };
  Pass render(const LocalCamera& camera) const;

  // (query, rendered) keypoint index pairs that pass Lowe's ratio test over the whole rendering and
  // lie within `radius_px` of each other once the query keypoint is moved by `shift`. The ratio
  // test over the whole image keeps repeated patterns (markings, parking rows) from matching a
  // neighbour; the window keeps only pairs that the camera explains. One query keypoint per
  // rendered keypoint.
  std::vector<std::pair<int, int>> matches(const Pass& p, double radius_px, cv::Point2d shift = {0, 0}) const;
  // The chance level of `matches`: the mean count in windows moved off in four directions (by 48 px,
  // or more for wide windows, so that they do not overlap the true ones).
  double chance(const Pass& p, double radius_px) const;
  // The rendered 3D point (local frame) of each match, with its query pixel.
  void correspondences(const Pass& p, double radius_px, std::vector<Eigen::Vector3d>& points,
                       std::vector<cv::Point2f>& pixels) const;
  // How well the camera's rendering matches the query: matches within `kSupportPx`.
  static constexpr double kSupportPx = 6.0;
  int support(const LocalCamera& camera) const;

 private:
  const ReferenceSurface& surface_;
  MatchOptions options_;
  Features query_;
};

}  // namespace skyreg::match
