// Matching the query against the reference rendered from a camera (RenderMatcher), on a web-map
// reference (synth --sat-sensor web): the rendering resamples the tile's noise and compression to the
// drone's resolution, so the query and the rendering are both smoothed before detection and matched
// with a looser ratio test. Near the true camera that must find several times the matches the raw
// images give, and a camera 30 m aside must still find next to none.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/io/image.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/match/reference_surface.hpp"
#include "skyreg/match/render_matching.hpp"
#include "skyreg/synth/generator.hpp"
#include "test_util.hpp"

using namespace skyreg;
namespace fs = std::filesystem;

namespace {
// The unsmoothed way: the raw images, Lowe's 0.8, one query keypoint per rendered one, 6 px.
int raw_support(const cv::Mat& query, const match::SurfaceView& view) {
  const match::MatchOptions o;
  cv::Mat inside;
  cv::erode(view.mask, inside, cv::Mat(), cv::Point(-1, -1), 4);
  const match::Features q = match::detect_features(query, o), r = match::detect_features(view.bgr, o, inside);
  std::vector<std::vector<cv::DMatch>> knn;
  cv::BFMatcher(cv::NORM_L2).knnMatch(q.descriptors, r.descriptors, knn, 2);
  std::vector<char> taken(r.keypoints.size(), 0);
  int n = 0;
  for (const auto& m : knn) {
    if (m.size() < 2 || !(m[0].distance < 0.8f * m[1].distance)) continue;
    const cv::Point2f d = r.keypoints[size_t(m[0].trainIdx)].pt - q.keypoints[size_t(m[0].queryIdx)].pt;
    if (std::hypot(d.x, d.y) > match::RenderMatcher::kSupportPx || taken[size_t(m[0].trainIdx)]) continue;
    taken[size_t(m[0].trainIdx)] = 1;
    ++n;
  }
  return n;
}
}  // namespace

// Urban 7 web, scene 1, view 0: one of the views pnp-dem failed on before the smoothing, because
// even its true camera's rendering matched the query in only 11 places (the last test needs 15).
TEST(RenderMatcher, SmoothingBothImagesFindsTheTrueCamerasMatchesOnAWebReference) {
  synth::SynthOptions o;
  o.preset = "urban";
  o.scenes = 2;
  o.views = 5;
  o.seed = 7;
  o.satellite_sensor = synth::satellite_sensor_by_name("web");
  o.progress = false;
  o.out = test::temp_path("render_matching", "urban7web");
  if (!fs::exists(o.out + "/manifest.json")) synth::run_synth(o);
  const std::string scene = o.out + "/scene_001";
  const recon::GeoReference ref = recon::load_tile_reference(scene + "/reference/tile.tif", scene + "/reference/dsm.tif",
                                                             geo::EarthModel::sphere());
  const io::EvalNpz gt = io::read_eval_npz(scene + "/queries/query_000.npz");
  const cv::Mat query = io::read_image_bgr(scene + "/queries/query_000.png");
  const match::ReferenceSurface surface(ref);
  const match::RenderMatcher matcher(query, surface, match::MatchOptions{});
  auto camera = [&](const Eigen::Vector3d& offset_enu) {
    match::LocalCamera c;
    c.K = gt.K;
    c.cam_to_local = surface.frame().enu_to_ecef_rotation().transpose() * gt.cam2world.topLeftCorner<3, 3>();
    c.centre = surface.frame().ecef_to_enu(gt.cam2world.topRightCorner<3, 1>()) + offset_enu;
    c.width = query.cols;
    c.height = query.rows;
    return c;
  };
  const match::LocalCamera truth = camera(Eigen::Vector3d::Zero());
  const int smoothed = matcher.support(truth), raw = raw_support(query, surface.render(truth));
  int aside = 0;
  for (const Eigen::Vector3d& d : {Eigen::Vector3d(30, 10, 0), Eigen::Vector3d(-30, 10, 0), Eigen::Vector3d(0, -30, 0)})
    aside = std::max(aside, matcher.support(camera(d)));
  const double magnification = surface.reference_px_per_pixel(truth);
  const int full_size = matcher.support(truth, /*full_size=*/true);
  std::printf("support of the true camera: %d (full size %d; raw images, ratio 0.8: %d); 30 m aside at most %d; "
              "reference px per px %.2f\n", smoothed, full_size, raw, aside, magnification);
  // The tile's 0.5 m pixels span 2.5 query pixels here: the smoothed matching detects at half size.
  EXPECT_LT(magnification, match::RenderMatcher::kHalfBelow);
  EXPECT_TRUE(matcher.detects_at_half(truth));
  EXPECT_GE(smoothed, 25);   // measured 35 (43 before half-size matching)
  EXPECT_GE(full_size, 30);  // measured 43
  EXPECT_LT(raw, 15);        // measured 11: what failed the view
  EXPECT_GE(smoothed, 2 * raw);
  EXPECT_LE(aside, 5);       // measured 1 (3 at full size)
  EXPECT_GE(smoothed, 8 * aside);
  // Half-size keypoints are put back in the full-size image's pixels.
  const match::RenderMatcher::Pass pass = matcher.render(truth);
  ASSERT_TRUE(pass.half);
  float right = 0, bottom = 0;
  for (const cv::KeyPoint& k : pass.rendered.keypoints) {
    right = std::max(right, k.pt.x);
    bottom = std::max(bottom, k.pt.y);
  }
  EXPECT_GT(right, 0.9f * float(query.cols));
  EXPECT_LT(right, float(query.cols));
  EXPECT_GT(bottom, 0.9f * float(query.rows));
  EXPECT_LT(bottom, float(query.rows));

  // A screening's rendering is ray-cast at half size (the detection's): its matches must be the
  // true camera's as the full-size rendering's are, in the full-size image's pixels.
  const match::RenderMatcher::Pass screen = matcher.render(truth, match::RenderMatcher::Mode::smoothed, false, true);
  ASSERT_TRUE(screen.half);
  ASSERT_TRUE(screen.rendered_half);
  EXPECT_FALSE(pass.rendered_half);
  const int screened = int(matcher.matches(screen, match::RenderMatcher::kSupportPx).size());
  int screened_aside = 0;
  for (const Eigen::Vector3d& d : {Eigen::Vector3d(30, 10, 0), Eigen::Vector3d(-30, 10, 0), Eigen::Vector3d(0, -30, 0)})
    screened_aside = std::max(screened_aside, int(matcher.matches(matcher.render(camera(d), match::RenderMatcher::Mode::smoothed,
                                                                                 false, true),
                                                                  match::RenderMatcher::kSupportPx).size()));
  // The mean offset from rendered to query keypoint over the matches within 3 px: a half-pixel
  // slip of the half-size camera would move every rendered keypoint by a full-size pixel.
  const auto mean_offset = [&](const match::RenderMatcher::Pass& p, int& n) {
    cv::Point2d sum(0, 0);
    const std::vector<std::pair<int, int>> m = matcher.matches(p, 3.0);
    for (const auto& [q, r] : m) sum += cv::Point2d(matcher.query(p).keypoints[size_t(q)].pt - p.rendered.keypoints[size_t(r)].pt);
    n = int(m.size());
    return n > 0 ? sum / n : sum;
  };
  int n_screen = 0, n_full = 0;
  const cv::Point2d o_screen = mean_offset(screen, n_screen), o_full = mean_offset(pass, n_full);
  std::printf("screening at half size: %d matches (30 m aside at most %d); mean offset within 3 px (%.2f, %.2f) over %d, "
              "the full-size rendering's (%.2f, %.2f) over %d\n", screened, screened_aside, o_screen.x, o_screen.y, n_screen,
              o_full.x, o_full.y, n_full);
  EXPECT_GE(screened, 3 * smoothed / 4);
  EXPECT_LE(screened_aside, 5);
  ASSERT_GE(n_screen, 10);
  EXPECT_LT(std::hypot(o_screen.x - o_full.x, o_screen.y - o_full.y), 0.4);
}
