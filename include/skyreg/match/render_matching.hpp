#pragma once
// Matching the query against the reference seen from a candidate query camera: the reference
// draped on its own surface (ReferenceSurface) and rendered at the query's size. Near the right
// camera the two images share their viewpoint, so descriptors agree far better than across the
// nadir-to-oblique gap, and every rendered keypoint has an exact 3D point (its ray's hit).
#include <mutex>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "skyreg/match/homography.hpp"
#include "skyreg/match/reference_surface.hpp"

namespace skyreg::match {

class RenderMatcher {
 public:
  // The query's own features (no tilts: a rendering from near its camera has its viewpoint), on the
  // image and on it smoothed like the renderings, at its size and at half, each made on first use.
  RenderMatcher(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o);
  // The same with the query's exact features given: detect_features(query_bgr, o), which the caller
  // has already made (pnp-dem: the untilted part of its query features).
  RenderMatcher(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o, Features query_exact);

  // A rendering is the reference resampled to the drone's resolution, several query pixels per
  // reference pixel, with the reference's own noise and compression blown up with it. So the search
  // smooths both it and the query by this Gaussian sigma (px) before detection, so that their
  // keypoints describe the same structure, and matches them with a looser ratio test than the
  // global matches: a rendering holds only the part of the reference the camera sees, so few
  // repeats get through. On the 65 views of the eight urban web-reference sets that pnp-dem failed
  // on without this, the rendering from the true camera matched the query in a median of 10 places
  // within 6 px (16 views in 15 or more, what the last test asks); smoothed in 26 (53 views); from
  // 30 m beside it in 0-2 either way. Smoothed matches are coarser, though, and the looser test lets
  // more wrong ones into a fit, so a found camera gets a last fit on the exact matches.
  static constexpr double kSmoothingPx = 0.8;
  static constexpr double kRatio = 0.9;
  // Where a rendering magnifies the reference at least twice (a reference pixel spans two or more
  // rendered ones: ReferenceSurface::reference_px_per_pixel <= kHalfBelow), it holds no detail finer
  // than two pixels, nor can the query's finer detail have a partner in it; so the smoothed
  // matching detects on both at half size, a quarter of the pixels, and puts the keypoints back at
  // full size.
  static constexpr double kHalfBelow = 0.5;

  enum class Mode {
    smoothed,  // the search's: both images smoothed, ratio kRatio
    exact,     // the images as they are, the options' ratio (that of the global matches)
  };
  struct Pass {
    LocalCamera camera;
    Mode mode = Mode::smoothed;
    bool half = false;  // smoothed, both images detected at half size (kHalfBelow)
    bool rendered_half = false;  // a screening's, ray-cast at half size too
    Features rendered;
    std::vector<std::vector<cv::DMatch>> knn;  // per query keypoint: its two nearest rendered ones
    // With mutual matching (uses_mutual_matching: a learned detector): per rendered keypoint, its
    // nearest query keypoint (-1: none); a pair must be each other's nearest instead of passing the ratio test.
    std::vector<int> rendered_nearest;
  };
  // `full_size`: no half-size detection, whatever the magnification. `screening`: a quick look
  // (pnp-dem's third round, which only asks whether a hypothesis seeds a search): where detected at
  // half size, it is also ray-cast at half size, a quarter of the rays, and smoothed as the
  // full-size rendering would be once shrunk. On five urban web and ideal sets
  // (512x384 and 1024x768) 27 views were registered against 24, none lost, and the failing views
  // took 10-15% less. The search's other renderings stay full-size ones shrunk: with every
  // rendering made so, the cameras found came out further off (urban 42 ideal at 1024x768, GE
  // 0.12 -> 0.18 m) and two hard round-3 views of the tests were lost.
  Pass render(const LocalCamera& camera, Mode mode = Mode::smoothed, bool full_size = false, bool screening = false) const;

  // (query, rendered) keypoint index pairs that pass the ratio test (or are mutual nearest
  // neighbours, uses_mutual_matching) over the whole rendering and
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
  // How well the camera's rendering matches the query: smoothed matches within `kSupportPx`.
  static constexpr double kSupportPx = 6.0;
  int support(const LocalCamera& camera, bool full_size = false) const;
  // Whether the smoothed matching of this camera's rendering is at half size (kHalfBelow).
  bool detects_at_half(const LocalCamera& camera) const;

  // The query's features a pass was matched with (of its mode and size).
  const Features& query(const Pass& p) const;

  // Where render()'s time went, summed over its calls (the search's profile in summary.json).
  struct Profile {
    int passes = 0;
    double raycast_s = 0, features_s = 0, matching_s = 0;
  };
  Profile profile() const;

 private:
  const ReferenceSurface& surface_;
  MatchOptions options_;
  std::vector<bool> mutual_by_part_;  // mutual_matching_by_part(options_)
  bool mutual_;                       // for any part: the rendered keypoints' nearest are needed
  cv::Mat query_bgr_;
  // The query's features per [mode is exact][half size], each made on first use (the exact full-size
  // ones may be given).
  mutable Features query_features_[2][2];
  mutable std::once_flag made_[2][2];
  // The last few renderings, by camera: the polish renders each camera it fits twice (its support,
  // then its exact matches), and the search's last camera is the polish's first.
  static constexpr size_t kRecentViews = 2;
  mutable std::mutex views_mutex_;
  mutable std::vector<std::pair<LocalCamera, SurfaceView>> recent_views_;
  SurfaceView view_from(const LocalCamera& camera) const;
  mutable std::mutex profile_mutex_;
  mutable Profile profile_;
};

}  // namespace skyreg::match
