#pragma once
// The feature-matching baseline family the paper compares against: keypoints and descriptors
// (SIFT, ORB, AKAZE, or ASIFT through OpenCV's affine wrapper), Lowe's ratio test, and a planar
// homography from USAC MAGSAC++; query pixels then take the reference's lat/lon through H.
#include <cmath>
#include <chrono>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/features2d.hpp>

#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/match/knn.hpp"
#include "skyreg/recon/reference.hpp"

namespace skyreg::match {

struct Matches;

struct MatchOptions {
  // sift | orb | akaze | asift, or a registered one (aliked-n16rot, sift-hardtfeat, ...), or a
  // combination of float-descriptor ones joined by '+' (sift+aliked-n16rot: the union of their matches).
  std::string detector = "sift";
  double ratio = 0.8;             // Lowe's ratio test
  // How query keypoints pair with reference ones: "ratio" (Lowe's test), "mutual" (mutual nearest
  // neighbours), or "auto": as a registered (learned) detector asks (RegisteredDetector::
  // mutual_matching), the ratio test for OpenCV's; each part of a combination by its own.
  // On synth urban 42 (query 0, ALIKED n16rot at the right turn) the ratio test kept 0-5 right
  // matches, mutual neighbours 27-53 of 130-350.
  std::string matching = "auto";
  // Keypoints kept per image, whatever the detector (strongest first; 0: all; like OpenCV's own cap,
  // keypoints tied with the last one kept stay). A reference over 1 Mpx keeps as many per
  // Mpx (detect_reference_features): a fixed cap spread a large reference's keypoints so thinly over
  // the whole scene that the part a drone sees kept too few (2048x1536 suburban satellite views,
  // seed 2027: pnp-dem failed on 7 of 10 views at 8000, on 1 at 25166).
  int max_features = 8000;
  double ransac_px = 4.0;         // MAGSAC++ threshold, reference pixels
  int min_inliers = 15;           // fewer: the registration failed
  // Vertical stretches of the query to detect on, besides the image itself (see detect_query_features).
  std::vector<double> query_tilts = {1.0, std::sqrt(2.0), 2.0};
  // Turns of the query (degrees, clockwise on screen) to detect on, after each tilt; empty:
  // query_rotations() chooses (one, unturned, for a rotation-invariant detector).
  std::vector<double> query_rotations_deg;
  // register: homography and pnp-dem match a query whose long side is over this many pixels scaled
  // down to it (0: always at full size); their results still cover every full-size pixel.
  int max_side = 1280;
  // pnp-dem's priors (register --focal, --heading, e.g. from the photo's EXIF/XMP): only cameras whose
  // focal is within the tolerance (relative) of focal_prior_px and whose heading (azimuth of the view,
  // clockwise from north) is within heading_tolerance_deg of heading_prior_deg are kept. 0 / NaN: none.
  double focal_prior_px = 0, focal_prior_tolerance = 0.15;
  double heading_prior_deg = std::nan(""), heading_tolerance_deg = 30;
  // pnp-dem: told when each search round starts (a failing view takes ~20 s), e.g. to print it.
  std::function<void(const std::string&)> on_stage;
  // pnp-dem, mast3r-pnp: the camera search stops once this many seconds have passed since `started`
  // (the registration's start; unset: the search's own) and fails, saying so (0: no limit). It is
  // checked between seeds and between pairs of hypotheses, so a search overruns it by at most one of those.
  double budget_s = 0;
  std::chrono::steady_clock::time_point started{};
  // pnp-dem's third round: hypotheses screened side by side, their seeds tried in the list's order,
  // so that any count finds the same camera (0: one per core, at most two; 1: one at a time).
  int screened_at_once = 0;
  // pnp-dem: matches from elsewhere (mast3r-pnp: MASt3R's descriptors), in the query's and the
  // reference's pixels, seed the search instead of the detector's ratio-test matches; the detector's
  // features still serve guided matching and the rendering tests.
  std::shared_ptr<const Matches> given_matches;
};

struct HomographyResult {
  bool ok = false;
  std::string failure;           // why not, when !ok
  cv::Matx33d H = cv::Matx33d::eye();  // query pixel -> reference pixel
  int query_keypoints = 0, ref_keypoints = 0, matches = 0, inliers = 0;
  double query_rotation_deg = 0;  // with several query turns: the one whose homography was kept
  // Seconds per stage, in order (query_features_s, knn_s, ransac_s): where a registration's time went.
  std::vector<std::pair<std::string, double>> stage_seconds;
};

// Keypoints and their descriptors (one row each); `binary` descriptors compare by Hamming distance.
// A combination of detectors (MatchOptions::detector "sift+aliked-n16rot") keeps each one's
// keypoints with its part's index in `part`; their float descriptors, zero-padded to the widest
// part's length, match only within their part (knn_match below), so the matches are the union of
// each detector's own.
struct Features {
  std::vector<cv::KeyPoint> keypoints;
  cv::Mat descriptors;
  bool binary = false;
  std::vector<int> part;  // empty: one detector's
  double distance(int i, const Features& other, int j) const;
};
// The detectors of a combination ("a+b" -> {a, b}); one name gives itself.
std::vector<std::string> detector_parts(const std::string& detector);
// The k nearest train keypoints of each query keypoint (knn.hpp's, by part for a combination's).
std::vector<std::vector<cv::DMatch>> knn_match(const Features& query, const Features& train, int k);
KnnBothWays knn_match_both_ways(const Features& query, const Features& train, int k_query, int k_train);
// A detector from outside OpenCV: the torch plugin's learned ones, registered by the CLI (or by a
// program linked with skyreg_features). `detect` gets an 8-bit BGR image, a mask (empty: none;
// keypoints only where it is non-zero) and a cap (0: none; else at most that many, the strongest).
struct RegisteredDetector {
  std::function<Features(const cv::Mat& bgr, const cv::Mat& mask, int cap)> detect;
  // 0: its descriptors do not depend on the image's rotation. Else they match only within about
  // this many degrees of upright, and the query is turned before detection (query_rotations).
  double upright_within_deg = 0;
  // MatchOptions::matching "auto": mutual nearest neighbours (true) or the ratio test.
  bool mutual_matching = true;
};
void register_detector(const std::string& name, RegisteredDetector d);
std::vector<std::string> registered_detectors();  // sorted
// The query turns detect_query_features uses: o.query_rotations_deg if given; else none (0) for a
// rotation-invariant detector; else the heading prior (the turn that puts north up: the view's
// azimuth) when there is one; else every 2 x upright_within_deg (rounded down to divide 360). A
// combination turns as its least rotation-invariant part needs (all its parts on every turn).
std::vector<double> query_rotations(const MatchOptions& o);
// The keypoint cap of a reference of that size: max_features, times its megapixels over 1 (0: none).
int feature_cap(const MatchOptions& o, cv::Size image);
// The SIFT of every "sift" detection (and of sift-hardtfeat's keypoints): the `cap` strongest (0: all).
cv::Ptr<cv::Feature2D> sift_detector(int cap);
// Throws skyreg::Error for an unknown detector. Keypoints only where `mask` (8-bit) is non-zero, if given.
Features detect_features(const cv::Mat& bgr, const MatchOptions& o, const cv::Mat& mask = cv::Mat());
// The reference image's features, capped by feature_cap (queries and renderings keep max_features).
Features detect_reference_features(const cv::Mat& bgr, const MatchOptions& o);
// The query's features over `o.query_tilts`: a drone camera has next to no roll, so the ground it
// sees at pitch p is foreshortened along the image's vertical axis by about sin(p). Detecting on the
// query stretched vertically by t (1 / sin(p)) undoes it for nadir reference keypoints; this is
// ASIFT's affine simulation restricted to the one tilt direction that occurs, at a fraction of its
// cost. Each stretched copy is then turned by each of query_rotations(o) (for detectors that need
// the query upright against a north-up reference); a keypoint found on a copy turned by r gets
// angle -r (the turn from the reference's upright keypoints to it). Keypoints are in the original
// image's pixels. `untilted`, if given and one copy is the image itself (tilt 1, turn 0), gets its
// features, detect_features(bgr, o), as they were detected (see has_untilted_copy).
Features detect_query_features(const cv::Mat& bgr, const MatchOptions& o, Features* untilted = nullptr);
bool has_untilted_copy(const MatchOptions& o);

// Keypoints matched between query and reference (ratio test): pixel positions, keypoint indices, counts.
struct Matches {
  std::vector<cv::Point2f> query, ref;
  std::vector<int> query_index, ref_index;
  std::vector<float> ratio;  // nearest / second-nearest descriptor distance (lower: more distinctive)
  int query_keypoints = 0, ref_keypoints = 0;
};
Matches match_features(const Features& query, const Features& ref, double ratio);
// By o.matching (ratio test or mutual nearest neighbours; a combination's parts each by its own).
Matches match_features(const Features& query, const Features& ref, const MatchOptions& o);
// Per part of o.detector (one entry for one detector): mutual nearest neighbours (o.matching
// "mutual", or "auto" and a registered detector that asks for them) or the ratio test. Throws skyreg::Error for an
// unknown o.matching.
std::vector<bool> mutual_matching_by_part(const MatchOptions& o);
bool uses_mutual_matching(const MatchOptions& o);  // for any part
// Whether keypoint i of f matches by mutual neighbours, by its part's rule.
inline bool mutual_for(const std::vector<bool>& by_part, const Features& f, int i) {
  return by_part[f.part.empty() ? 0 : size_t(f.part[size_t(i)])];
}
// The matches of each query keypoint by its part's rule (ratio test at o.ratio, or mutual
// neighbours), from both ways' neighbours (knn_match_both_ways(query, ref, 2, >= 1)).
Matches matches_by_rule(const Features& query, const Features& ref, const KnnBothWays& both, const MatchOptions& o);
// Query and reference keypoints each other's nearest, from both ways' neighbours found (knn_match(query,
// ref, 2) and knn_match(ref, query, >= 1)); `ratio` is still the nearest over the second nearest.
Matches mutual_matches(const Features& query, const Features& ref, const std::vector<std::vector<cv::DMatch>>& query_to_ref,
                       const std::vector<std::vector<cv::DMatch>>& ref_to_query);
// The same from the query's two nearest reference keypoints already found (knn_match(query, ref, 2)).
Matches ratio_test_matches(const Features& query, const Features& ref, const std::vector<std::vector<cv::DMatch>>& knn,
                           double ratio);
Matches match_features(const cv::Mat& query_bgr, const cv::Mat& ref_bgr, const MatchOptions& o);

// Throws skyreg::Error for an unknown detector; a registration that fails returns ok = false.
HomographyResult estimate_homography(const cv::Mat& query_bgr, const cv::Mat& ref_bgr, const MatchOptions& o);
// The same against the reference's features already detected (detect_reference_features(ref_bgr, o)).
// With several query turns (query_rotations), each turn is matched and fitted on its own and the
// homography with the most inliers is kept.
HomographyResult estimate_homography(const cv::Mat& query_bgr, const Features& ref_features, const MatchOptions& o);

// Why H (query pixels to reference pixels) cannot be a drone's view of the ground at `query_point`
// (the inliers' centroid), or "" when it can: a view from above never mirrors the ground (the
// reference is read north-up, not mirrored), and its foreshortening stays under 10:1 (80 degrees
// off nadir is 5.8:1); a homography fitted to matches on a line squeezes the view far more.
std::string implausible_homography(const cv::Matx33d& H, const cv::Point2d& query_point);

// lat/lon/alt of every query pixel through H (bilinear ECEF of the reference); invalid off the reference.
io::LatLonMap transfer_by_homography(const cv::Matx33d& H, int query_width, int query_height,
                                     const recon::GeoReference& ref);

// The retrieval-style floor: every pixel gets the reference centre's lat/lon.
io::LatLonMap transfer_centre(int query_width, int query_height, const recon::GeoReference& ref);

}  // namespace skyreg::match
