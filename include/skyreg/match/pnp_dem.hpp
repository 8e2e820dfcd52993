#pragma once
// The classical 3D-aware baseline: feature matches, reference keypoints lifted to 3D from the
// reference's surface (DEM or depth), PnP with an unknown focal inside RANSAC, refinement, then every
// query pixel ray-cast onto the reference surface mesh (Embree) for its ECEF point.
#include <limits>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/match/homography.hpp"
#include "skyreg/match/prepared_reference.hpp"
#include "skyreg/match/reference_surface.hpp"

namespace skyreg::match {

// How the true query camera, when it is known (synthetic data), fares with pnp-dem's matches and
// its last test: a failure whose true camera passes that test is the search's (the camera was there
// to be found), one whose true camera fails it is the matches' (no search could have accepted it).
struct TrueCameraCheck {
  int global_inliers = 0;    // ratio-test matches with a 3D point that it projects within ransac_px
  int guided_matches = 0;    // guided matching around it (8 px window, as the search's narrow step)
  double guided_chance = 0;  // their chance level (windows shifted 48 px), as decoy_matches
  int render_support = 0;    // matches within 6 px of the reference rendered from it
  double render_chance = 0;  // their chance level
  bool passes_render_test = false;  // render_support >= min_inliers
  double found_offset_m = std::numeric_limits<double>::quiet_NaN();  // found camera's centre to its (ok only)
  double seconds = 0;        // the check's own time, not part of the search's
};

struct PnpResult {
  bool ok = false;
  std::string failure;
  camera::PinholeCamera camera;  // the query camera, cam2world in ECEF
  int query_keypoints = 0, ref_keypoints = 0, matches = 0, lifted = 0, inliers = 0;
  int guided_matches = 0;        // the guided matches the camera was fitted to (0 if it was not)
  int rendered_matches = 0;      // the matches against a rendering it was fitted to (0 if it was not)
  double decoy_matches = 0;      // chance level of those matches: their count in windows shifted off
                                 // the camera's projections
  double inlier_hull_fraction = 0;  // of the query image, covered by the inliers' convex hull
  int render_support = 0;        // query matches within 6 px of the reference rendered from the camera
  double reprojection_px = 0;    // RMS over the inliers after refinement
  bool stopped_at_budget = false;  // the search ran out of MatchOptions::budget_s
  int search_round = 0;          // which search found the camera: 1 (all matches), 2 (the most
                                 // distinctive ones), 3 (upright hypotheses screened by rendering);
                                 // 0 when none did
  int renderings = 0;            // the reference rendered from a candidate camera, how many times
  // Seconds per stage, in order: features_matching_s, then search_round1_s ... for the rounds run,
  // then the time inside them spent in RANSAC PnP and in renderings (in_*_s).
  std::vector<std::pair<std::string, double>> stage_seconds;
  std::optional<TrueCameraCheck> true_camera;  // when the true camera was given
};

// Focal search over a log-spaced grid (0.3 to 3 image widths) with RANSAC PnP at each, then a joint
// refinement of focal and pose on the inliers (OpenCV calibrateCamera, principal point fixed at the
// image centre, no distortion), grown by guided matching and by matching against the reference
// rendered from the camera (RenderMatcher). A camera is returned only when it is above the surface,
// its inliers spread over the image, it explains 3x more matches than chance and its rendering
// matches the query; a second, longer search runs when the first finds none, and a third when that
// finds none either.
PnpResult estimate_pnp_unknown_focal(const cv::Mat& query_bgr, const recon::GeoReference& ref, const MatchOptions& o);
// The same on a surface already built (one per reference serves the search and the ray cast).
PnpResult estimate_pnp_unknown_focal(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o);
// The same with the surface and the reference's features made once for all its queries. With
// `truth` (the true camera of `query_bgr`'s pixels), the result also has its TrueCameraCheck; the
// search does not see it.
PnpResult estimate_pnp_unknown_focal(const cv::Mat& query_bgr, const PreparedReference& ref, const MatchOptions& o,
                                     const camera::PinholeCamera* truth = nullptr);

// pnp-dem's last test of the camera it found: the reference rendered from that camera, measured
// once more at full size, must match the query in at least `min_inliers` places (the rule every
// candidate passed at search time) and in at least half as many as the camera has inliers. The
// failure message when it does not, empty when it does.
std::string render_confirmation_failure(int inliers, int render_support, int min_inliers);

// Whether a world-to-camera rotation (local frame, z up) is a drone camera's: looking down (the
// optical axis at least ~3 degrees below the horizon) and rolled less than `max_roll_deg` about it,
// upside down excluded; within ~6 degrees of straight down any rotation is (roll is heading there).
bool is_upright_drone_camera(const cv::Matx33d& world_to_camera, double max_roll_deg);

// The query camera implied by a registration: a pinhole camera (principal point at the centre,
// square pixels) fitted to query pixels and their ECEF points by RANSAC PnP over the focal grid,
// then a joint focal + pose refinement. nullopt when fewer than `min_inliers` points, or under half
// of them, fit within `px`, or when the focal ends at either end of the grid (0.3-3 image widths).
struct CameraFit {
  camera::PinholeCamera camera;
  int inliers = 0, points = 0;
  double rms_px = 0;  // over the inliers
};
std::optional<CameraFit> fit_camera_to_points(const std::vector<cv::Point2f>& pixels,
                                              const std::vector<Eigen::Vector3d>& ecef, int width, int height,
                                              const geo::EarthModel& earth, int min_inliers = 15, double px = 4.0);

// lat/lon/alt of every query pixel: its ray from `cam` intersected with the reference's surface.
io::LatLonMap raycast_onto_reference(const camera::PinholeCamera& cam, const recon::GeoReference& ref);
io::LatLonMap raycast_onto_reference(const camera::PinholeCamera& cam, const ReferenceSurface& surface);

}  // namespace skyreg::match
