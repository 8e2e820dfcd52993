// The classical 3D-aware baseline on synthetic urban views with exact cameras: PnP with an unknown
// focal, seeded by global matches and grown by guided matching and matching against renderings of
// the reference, must recover the camera, and refuse what it cannot.
#include <chrono>
#include <gtest/gtest.h>

#include <Eigen/Geometry>

#include <cmath>
#include <filesystem>
#include <random>

#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/eval/protocol.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/match/pnp_dem.hpp"
#include "skyreg/synth/generator.hpp"

using namespace skyreg;
namespace fs = std::filesystem;

namespace {
struct UrbanScene {
  fs::path dir;
  explicit UrbanScene(uint64_t seed = 42, int scenes = 1, bool vehicles_move = false, const std::string& sensor = "ideal")
      : dir(fs::temp_directory_path() / ("skyreg_test_pnp_" + std::to_string(::getpid()) + "_" + std::to_string(seed) +
                                         (vehicles_move ? "_moved" : "") + "_" + sensor)) {
    synth::SynthOptions o;
    o.preset = "urban";
    o.scenes = scenes;
    o.views = 5;
    o.seed = seed;
    o.vehicles_move = vehicles_move;  // most cases below were found on single-capture scenes
    o.satellite_sensor = synth::satellite_sensor_by_name(sensor);
    o.out = dir.string();
    o.progress = false;
    synth::run_synth(o);
  }
  ~UrbanScene() { fs::remove_all(dir); }
  fs::path scene_dir(int scene) const { return dir / ("scene_00" + std::to_string(scene)); }
  recon::GeoReference reference(int scene = 0) const {
    const fs::path r = scene_dir(scene) / "reference";
    return recon::load_tile_reference((r / "tile.tif").string(), (r / "dsm.tif").string(), geo::EarthModel::sphere());
  }
  // A query's path without its extension (.png: the image, .npz: its ground truth).
  std::string query(int scene, int view) const {
    return (scene_dir(scene) / "queries" / ("query_00" + std::to_string(view))).string();
  }
};

// pnp-dem on one view, with its ground truth and how far the camera it found is from the true one.
struct PnpOnView {
  recon::GeoReference ref;
  io::EvalNpz gt;
  match::PnpResult r;
  double centre_err_m = 0;  // when r.ok
};
PnpOnView pnp_on_view(const UrbanScene& s, int scene, int view) {
  PnpOnView v{s.reference(scene), io::read_eval_npz(s.query(scene, view) + ".npz"), {}, 0};
  v.r = match::estimate_pnp_unknown_focal(io::read_image_bgr(s.query(scene, view) + ".png"), v.ref, match::MatchOptions{});
  if (v.r.ok) v.centre_err_m = (v.r.camera.center() - v.gt.cam2world.topRightCorner<3, 1>()).norm();
  return v;
}
}  // namespace

TEST(PnpDem, RecoversUrbanCamerasAndNeverAcceptsAFarOffOne) {
  const UrbanScene s;
  const recon::GeoReference ref = s.reference(0);
  const match::PreparedReference prepared(ref);  // its keypoints and surface serve all five views, as in bench
  int recovered = 0, wrong = 0, grown = 0;
  for (int v = 0; v < 5; ++v) {
    const std::string q = s.query(0, v);
    const io::EvalNpz gt = io::read_eval_npz(q + ".npz");
    const match::PnpResult r =
        match::estimate_pnp_unknown_focal(io::read_image_bgr(q + ".png"), prepared, match::MatchOptions{});
    if (!r.ok) {
      std::printf("view %d: %s\n", v, r.failure.c_str());
      continue;
    }
    const double centre_err = (r.camera.center() - gt.cam2world.topRightCorner<3, 1>()).norm();
    const double focal_err = std::abs(r.camera.K(0, 0) / gt.K(0, 0) - 1);
    const double ge = eval::evaluate_dense(gt.gps, match::raycast_onto_reference(r.camera, ref)).median_m;
    std::printf("view %d: %d matches, %d guided, %d rendered, %d inliers; centre off by %.2f m, focal by %.2f%%, "
                "GE %.2f m\n", v, r.matches, r.guided_matches, r.rendered_matches, r.inliers, centre_err,
                100 * focal_err, ge);
    if (centre_err < 3.0 && focal_err < 0.03 && ge < 2.0) ++recovered;
    if (ge > 20.0) ++wrong;
    grown += r.guided_matches > 0 || r.rendered_matches > 0;
  }
  // Seed 42, scene 0 (measured: all five views to under 2 m and 1%; before matching against
  // renderings, view 3 was refused and view 2 was 2.3 m off). At least two cameras were fitted to
  // more than the global matches (guided or rendered ones).
  EXPECT_GE(recovered, 4);
  EXPECT_EQ(wrong, 0);
  EXPECT_GE(grown, 2);
}

// Seed 7, scene 1, view 3 looks into a street canyon of repeated facades. Reprojection alone
// preferred a camera 150 m underground looking up through the surface (focal 176 px instead of 343,
// 27 of 52 guided matches, 181 m off): the fitted camera must be above the surface beneath it.
TEST(PnpDem, NeverReturnsACameraBelowTheSurface) {
  const UrbanScene s(7, 2);
  const geo::EarthModel earth = geo::EarthModel::sphere();
  const recon::GeoReference ref = s.reference(1);
  const match::PnpResult r =
      match::estimate_pnp_unknown_focal(io::read_image_bgr(s.query(1, 3) + ".png"), ref, match::MatchOptions{});
  if (!r.ok) {  // refusing is allowed (it is what happens now); an impossible camera is not
    std::printf("refused: %s\n", r.failure.c_str());
    return;
  }
  const geo::Geodetic c = earth.to_geodetic(r.camera.center());
  const auto px = ref.tile_pixel(c.lat_deg, c.lon_deg);
  double lat = 0, lon = 0, surface_alt = 1e9;
  if (!px || !ref.geodetic_at(px->x(), px->y(), lat, lon, surface_alt))
    for (size_t i = 0; i < ref.geodetic.alt.size(); ++i)  // off the tile: at least the lowest surface point
      if (ref.valid.data[i]) surface_alt = std::min(surface_alt, ref.geodetic.alt.data[i]);
  std::printf("camera at %.1f m, surface under it at %.1f m, focal %.0f px\n", c.alt_m, surface_alt, r.camera.K(0, 0));
  EXPECT_GT(c.alt_m, surface_alt);
}

// Seed 2027, scene 2, view 0: repeated facades give hundreds of chance matches, and the best camera
// (288 m off) explained 15 of them while windows shifted 48 px off its projections collected 24 on
// average. It must be refused, not returned.
// The same failing search (~50 s without a limit) stopped by MatchOptions::budget_s: it fails within
// the budget plus one seed or hypothesis, and says why.
TEST(PnpDem, RefusesACameraNoBetterThanChanceAndStopsAtATimeBudget) {
  const UrbanScene s(2027, 3);
  const recon::GeoReference ref = s.reference(2);
  const std::string q = s.query(2, 0);
  const cv::Mat query = io::read_image_bgr(q + ".png");
  const match::PnpResult r = match::estimate_pnp_unknown_focal(query, ref, match::MatchOptions{});
  EXPECT_FALSE(r.stopped_at_budget);
  if (r.ok) {  // a right camera would be welcome
    const io::EvalNpz gt = io::read_eval_npz(q + ".npz");
    EXPECT_LT(eval::evaluate_dense(gt.gps, match::raycast_onto_reference(r.camera, ref)).median_m, 20.0);
    EXPECT_GE(r.inliers, 3 * r.decoy_matches);
  } else {
    EXPECT_NE(r.failure.find("than chance"), std::string::npos) << r.failure;
  }

  match::MatchOptions o;
  o.budget_s = 4;
  o.started = std::chrono::steady_clock::now();
  const match::PnpResult b = match::estimate_pnp_unknown_focal(query, ref, o);
  const double took = std::chrono::duration<double>(std::chrono::steady_clock::now() - o.started).count();
  ASSERT_FALSE(b.ok);
  EXPECT_TRUE(b.stopped_at_budget);
  EXPECT_NE(b.failure.find("time budget (4 s)"), std::string::npos) << b.failure;
  EXPECT_GE(took, 4.0);
  EXPECT_LT(took, 20.0);  // the overrun: one seed or hypothesis list, a few seconds on 2 cores
  std::printf("with a 4 s budget: stopped after %.1f s: %s\n", took, b.failure.c_str());
}

// Seed 42, scene 0, view 3 with the drone capture's vehicles moved: the view is mostly parking lots,
// and 16 of 321 global matches are right. The short RANSAC's best cameras (600-900 px focals,
// hundreds of metres off) are refused; the second round, sampling the most distinctive matches,
// finds a rough pose that matching against renderings of the reference turns into the camera. (On
// some CPUs, an AMD EPYC with AVX2 among them, the first round finds it already: the same code and
// packages give other results in the last bits there, and the RANSAC draws land otherwise.)
TEST(PnpDem, RecoversAParkingLotViewWhoseCarsMoved) {
  const PnpOnView v = pnp_on_view(UrbanScene(42, 1, true), 0, 3);
  const match::PnpResult& r = v.r;
  const io::EvalNpz& gt = v.gt;
  ASSERT_TRUE(r.ok) << r.failure;
  const double centre_err = v.centre_err_m;
  std::printf("%d matches, %d inliers, rendering support %d; centre off by %.2f m, focal %.1f px (true %.1f)\n",
              r.matches, r.inliers, r.render_support, centre_err, r.camera.K(0, 0), gt.K(0, 0));
  EXPECT_GE(r.search_round, 1);
  EXPECT_LE(r.search_round, 2);  // not the third: the RANSAC searches find it
  EXPECT_LT(centre_err, 3.0);
  EXPECT_NEAR(r.camera.K(0, 0) / gt.K(0, 0), 1.0, 0.03);
}

// Urban seed 1 (two scenes, vehicles moved: synth's default), scene 0, view 4: RANSAC's second
// round offers a camera at 150 px (0.29 image widths, below the 0.3-3 widths searched; the true
// focal is 343 px) 100 m off, whose 20 inliers, bunched in 2% of the image, pass the chance and
// rendering tests (support 22). A focal run to the end of the search range is refused, and the
// search goes on to the true camera (0.6 m off, focal 341 px).
TEST(PnpDem, RefusesACameraWhoseFocalRanToTheEndOfTheSearchRange) {
  const PnpOnView v = pnp_on_view(UrbanScene(1, 2, true), 0, 4);
  std::printf("ok %d, round %d, focal %.1f px (true %.1f), centre off by %.2f m\n", v.r.ok, v.r.search_round,
              v.r.ok ? v.r.camera.K(0, 0) : 0.0, v.gt.K(0, 0), v.centre_err_m);
  ASSERT_TRUE(v.r.ok) << v.r.failure;
  EXPECT_LT(v.centre_err_m, 3.0);
  EXPECT_NEAR(v.r.camera.K(0, 0) / v.gt.K(0, 0), 1.0, 0.03);
}

// Seed 2027, scene 0, view 0 is mostly facades: 8 of its 254 global matches are right. With
// OpenCV's RANSAC (4-point samples: clean w^4 of the time at an inlier ratio w) neither RANSAC
// search found its camera, and the third round did (GE 1.10 m, the centre 7.2 m off along the
// focal-distance ambiguity, focal 7% long). With P3P triples and every solution scored
// (ransac_at_focal, clean w^3 of the time) the first round finds it: GE 0.30 m, 0.6 m off, focal
// 0.4% short (AMD EPYC, AVX2). A chance camera is ~100 m off.
TEST(PnpDem, RecoversAFacadeViewWithFewRightMatches) {
  const PnpOnView v = pnp_on_view(UrbanScene(2027, 1, true), 0, 0);
  const match::PnpResult& r = v.r;
  const io::EvalNpz& gt = v.gt;
  ASSERT_TRUE(r.ok) << r.failure;
  const double centre_err = v.centre_err_m;
  const double ge = eval::evaluate_dense(gt.gps, match::raycast_onto_reference(r.camera, v.ref)).median_m;
  std::printf("round %d: %d matches, %d inliers, rendering support %d; centre off by %.2f m, focal %.1f px (true %.1f), "
              "GE %.2f m\n", r.search_round, r.matches, r.inliers, r.render_support, centre_err, r.camera.K(0, 0),
              gt.K(0, 0), ge);
  EXPECT_LT(centre_err, 10.0);
  EXPECT_NEAR(r.camera.K(0, 0) / gt.K(0, 0), 1.0, 0.1);
  EXPECT_LT(ge, 2.0);
}

// A view of a web-map reference (synth --sat-sensor web) that only the third search registers:
// found there, near its true camera (within `max_offset_m`, focal within 3%, or within 10% where
// the camera lies along the focal-distance ambiguity), whose global inliers, what makes the view
// hard, must be fewer than `true_inliers_below`; its median error under 2 m.
namespace {
// `one_at_a_time_too`: the search again with its hypotheses screened one at a time must find the
// very same camera (they are screened two at a time, and their seeds tried in order).
void expect_third_search_finds_web_view(uint64_t seed, int scenes, int scene, int view, int true_inliers_below,
                                        double max_offset_m = 3.0, bool one_at_a_time_too = false) {
  const UrbanScene s(seed, scenes, true, "web");
  const recon::GeoReference ref = s.reference(scene);
  const std::string q = s.query(scene, view);
  const camera::PinholeCamera truth = io::read_eval_npz(q + ".npz").camera();
  const match::PreparedReference prepared(ref);
  match::MatchOptions two;
  two.screened_at_once = 2;
  const cv::Mat query = io::read_image_bgr(q + ".png");
  const match::PnpResult r = match::estimate_pnp_unknown_focal(query, prepared, two, &truth);
  if (one_at_a_time_too) {
    match::MatchOptions one;
    one.screened_at_once = 1;
    const match::PnpResult r1 = match::estimate_pnp_unknown_focal(query, prepared, one);
    ASSERT_EQ(r1.ok, r.ok) << r1.failure;
    // (the pair of the hypothesis that found it was screened too: one or two renderings more)
    EXPECT_GE(r.renderings, r1.renderings);
    EXPECT_LE(r.renderings, r1.renderings + 2);
    EXPECT_EQ(r1.inliers, r.inliers);
    EXPECT_EQ(r1.camera.K, r.camera.K);
    EXPECT_EQ(r1.camera.cam2world, r.camera.cam2world);
  }
  ASSERT_TRUE(r.ok) << r.failure;
  ASSERT_TRUE(r.true_camera.has_value());
  const double ge =
      eval::evaluate_dense(io::read_eval_npz(q + ".npz").gps, match::raycast_onto_reference(r.camera, ref)).median_m;
  std::printf("round %d, %d inliers, support %d; true camera: %d global inliers, %d guided; found %.2f m off, focal "
              "%.3f of the true one, GE %.2f m\n",
              r.search_round, r.inliers, r.render_support, r.true_camera->global_inliers, r.true_camera->guided_matches,
              r.true_camera->found_offset_m, r.camera.K(0, 0) / truth.K(0, 0), ge);
  EXPECT_EQ(r.search_round, 3);
  EXPECT_LT(r.true_camera->global_inliers, true_inliers_below);
  EXPECT_LT(r.true_camera->found_offset_m, max_offset_m);
  EXPECT_NEAR(r.camera.K(0, 0) / truth.K(0, 0), 1.0, max_offset_m > 3.0 ? 0.1 : 0.03);
  EXPECT_LT(ge, 2.0);
}
}  // namespace

// Urban 7 web, scene 1, view 1: the true camera explains 5 of the 202 global matches, and the
// upright hypothesis near it (1.7 m) has 6 inliers, no more than hundreds of chance ones (rank 123
// of 366, while 40 are screened), but the most guided matches over chance (85; the next 29).
// Screened among those, it is found: 0.2 m off with OpenCV's RANSAC in the screening, 5.9 m off
// along the focal-distance ambiguity (focal 4.4% long, GE 0.73 m) with ransac_at_focal.
TEST(PnpDem, FindsAWebReferenceViewAmongTheHypothesesWithMostGuidedMatches) {
  expect_third_search_finds_web_view(7, 2, 1, 1, 8, 8.0);
}

// Urban 7 web, scene 5, view 2: the true camera explains 6 of the global matches (a hypothesis
// needs 6 inliers), and no hypothesis from uniform triples comes within 30 m of it. Triples whose
// matches lie within 150 m of each other in 3D are clean far more often, and one of them seeds the
// camera (1.1 m off); the view failed before them.
TEST(PnpDem, FindsAViewFromTriplesOfMatchesCloseTogether) { expect_third_search_finds_web_view(7, 6, 5, 2, 7); }

// Urban 31337 web, scene 0, view 3: the true camera explains 4 of the global matches, fewer than a
// hypothesis of the other lists needs (6). The last list, local triples whose cameras have 4 or 5
// inliers, finds it (1.1 m off); it failed before.
TEST(PnpDem, FindsAViewWhoseTrueCameraExplainsFourGlobalMatches) {
  expect_third_search_finds_web_view(31337, 1, 0, 3, 6, 3.0, /*one_at_a_time_too=*/true);
}

// Urban 555 web, scene 0, view 0: the true camera explains 3 of the 168 global matches, too few for
// any triple of them. Of the 26430 knn pairs (5 nearest query keypoints of each reference one, no
// ratio test) 90 are right, and they agree with each other's similarity (size ratio, orientation
// difference) where wrong ones do not: local triples of the 500 pairs most agreed with find the
// camera (1.5 m off; on some CPUs, an AMD EPYC with AVX2 among them, 6.6 m off along the
// focal-distance ambiguity, focal 5% long, median error 0.73 m). It failed before.
TEST(PnpDem, FindsAViewFromKnnPairsThatAgreeWithTheirNeighbours) {
  expect_third_search_finds_web_view(555, 1, 0, 0, 4, /*max_offset_m=*/10.0);
}

namespace {
// World-to-camera rotation (ENU, z up) of a camera at `heading` (from north, clockwise), `pitch`
// below the horizon and `roll` about its optical axis, degrees.
cv::Matx33d drone_rotation(double heading, double pitch, double roll) {
  const double h = heading * M_PI / 180, p = pitch * M_PI / 180, r = roll * M_PI / 180;
  const cv::Vec3d z(std::cos(p) * std::sin(h), std::cos(p) * std::cos(h), -std::sin(p));
  const cv::Vec3d x0(std::cos(h), -std::sin(h), 0), y0 = z.cross(x0);
  const cv::Vec3d x = std::cos(r) * x0 + std::sin(r) * y0, y = -std::sin(r) * x0 + std::cos(r) * y0;
  return {x[0], x[1], x[2], y[0], y[1], y[2], z[0], z[1], z[2]};
}
}  // namespace

// The last test, with the support measured again at full size: the cases that decided it (a camera
// 176 m off with 21 inliers and a support of 11; one 355 m off with 113 and 25; right ones with 19
// inliers and 19, 25 and 21).
TEST(PnpDem, TheFoundCameraMustBeConfirmedByItsRenderingAsEveryCandidateWas) {
  EXPECT_EQ(match::render_confirmation_failure(21, 11, 15),
            "the camera found (21 inliers) is not confirmed by its rendering of the reference, which matches the "
            "query in only 11 places (15 needed)");
  EXPECT_EQ(match::render_confirmation_failure(113, 25, 15),
            "the camera found (113 inliers) is not confirmed by its rendering of the reference, which matches the "
            "query in only 25 places (57 needed)");
  EXPECT_EQ(match::render_confirmation_failure(19, 19, 15), "");
  EXPECT_EQ(match::render_confirmation_failure(25, 21, 15), "");
  EXPECT_EQ(match::render_confirmation_failure(30, 15, 15), "");   // both bounds inclusive
  EXPECT_NE(match::render_confirmation_failure(31, 15, 15), "");
  EXPECT_NE(match::render_confirmation_failure(15, 14, 15), "");
}

// The third search keeps only cameras a drone can have. Roll is measured about the optical axis at
// any pitch (at 60 degrees, a camera rolled 16 degrees tilts its x axis by only 8), and a camera
// upside down has a level x axis too.
TEST(PnpDem, UprightDroneCamerasLookDownWithTheHorizonLevel) {
  EXPECT_TRUE(match::is_upright_drone_camera(drone_rotation(30, 45, 0), 15));
  EXPECT_TRUE(match::is_upright_drone_camera(drone_rotation(200, 45, 10), 15));
  EXPECT_TRUE(match::is_upright_drone_camera(drone_rotation(300, 60, -14), 15));
  EXPECT_FALSE(match::is_upright_drone_camera(drone_rotation(300, 60, 16), 15));
  EXPECT_FALSE(match::is_upright_drone_camera(drone_rotation(30, 45, 180), 15));
  EXPECT_FALSE(match::is_upright_drone_camera(drone_rotation(30, 45, -170), 15));
  EXPECT_FALSE(match::is_upright_drone_camera(drone_rotation(30, -10, 0), 15));  // looking up
  EXPECT_FALSE(match::is_upright_drone_camera(drone_rotation(30, 2, 0), 15));    // at the horizon
  EXPECT_TRUE(match::is_upright_drone_camera(drone_rotation(30, 89, 90), 15));   // straight down
  EXPECT_TRUE(match::is_upright_drone_camera(drone_rotation(30, 30, 25), 30));
}

TEST(PnpDem, AReferenceWithoutKnownSurfaceIsRefused) {
  recon::GeoReference ref;
  ref.bgr = cv::Mat(64, 64, CV_8UC3, cv::Scalar(90, 90, 90));
  ref.ecef = Raster<Eigen::Vector3d>(64, 64, Eigen::Vector3d::Constant(NAN));
  ref.valid = Raster<uint8_t>(64, 64, 0);
  const cv::Mat q(48, 64, CV_8UC3, cv::Scalar(90, 90, 90));
  EXPECT_THROW(match::estimate_pnp_unknown_focal(q, ref, match::MatchOptions{}), Error);
}

// The query camera summary.json reports for the point-map methods: fitted to pixels and their ECEF
// points, it is the true camera when they are exact, and no camera when most of them are wrong.
TEST(PnpDem, ACameraFittedToRegisteredPixelsIsTheTrueOneOrNone) {
  const geo::EarthModel earth = geo::EarthModel::sphere();
  const geo::EnuFrame frame({41.88, -87.63, 180}, earth);
  const int W = 320, H = 240;
  const double f = 300;
  const Eigen::Vector3d C(10, -20, 100), right(1, 0, 0), forward = Eigen::Vector3d(0, 1, -1).normalized();
  Eigen::Matrix3d R;  // camera axes (x right, y down, z forward) in ENU
  R << right, forward.cross(right), forward;
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> pu(0, W - 1), pv(0, H - 1), depth(80, 150), off(-300, 300);
  std::vector<cv::Point2f> pixels;
  std::vector<Eigen::Vector3d> points, scrambled;
  for (int i = 0; i < 800; ++i) {
    const double u = pu(rng), v = pv(rng), z = depth(rng);
    const Eigen::Vector3d Xc((u - W / 2.0) / f * z, (v - H / 2.0) / f * z, z);
    pixels.emplace_back(float(u), float(v));
    points.push_back(frame.enu_to_ecef(C + R * Xc));
    // 60% of them moved anywhere: no camera explains most of the points.
    scrambled.push_back(i % 5 < 3 ? frame.enu_to_ecef(Eigen::Vector3d(off(rng), off(rng), off(rng) / 10)) : points.back());
  }
  const std::optional<match::CameraFit> fit = match::fit_camera_to_points(pixels, points, W, H, earth);
  ASSERT_TRUE(fit.has_value());
  EXPECT_NEAR(fit->camera.K(0, 0) / f, 1.0, 1e-3);
  EXPECT_LT((fit->camera.center() - frame.enu_to_ecef(C)).norm(), 0.05);
  EXPECT_LT((fit->camera.rotation() - frame.enu_to_ecef_rotation() * R).norm(), 1e-3);
  EXPECT_EQ(fit->inliers, 800);
  EXPECT_FALSE(match::fit_camera_to_points(pixels, scrambled, W, H, earth).has_value());
  EXPECT_THROW(match::fit_camera_to_points(pixels, std::vector<Eigen::Vector3d>(3), W, H, earth), Error);
}

// A reference's keypoints and surface, made once and shared by its queries (bench), give every query
// exactly what a fresh reference gives it.
TEST(PnpDem, APreparedReferenceMakesEachPartOnceAndChangesNoResult) {
  const UrbanScene s(7);
  const recon::GeoReference ref = s.reference(0);
  const match::PreparedReference prepared(ref);
  match::MatchOptions o, orb;
  orb.detector = "orb";
  EXPECT_EQ(&prepared.surface(), &prepared.surface());
  EXPECT_EQ(&prepared.features(o), &prepared.features(o));
  EXPECT_NE(&prepared.features(o), &prepared.features(orb));  // per detector
  EXPECT_TRUE(prepared.features(orb).binary);
  match::MatchOptions fewer = o;
  fewer.max_features = 300;
  EXPECT_NE(&prepared.features(o), &prepared.features(fewer));  // per keypoint cap
  EXPECT_LE(prepared.features(fewer).keypoints.size(), 310u);
  // A reference's features, cap grown with its area: on a 1.44 Mpx copy, 1.44x the query's cap.
  recon::GeoReference large = ref;
  cv::resize(ref.bgr, large.bgr, cv::Size(1200, 1200), 0, 0, cv::INTER_CUBIC);
  const match::PreparedReference prepared_large(large);
  const match::Features& fl = prepared_large.features(fewer);
  const match::Features direct = match::detect_reference_features(large.bgr, fewer);
  ASSERT_EQ(fl.keypoints.size(), direct.keypoints.size());
  EXPECT_GE(fl.keypoints.size(), 432u);
  for (size_t i = 0; i < fl.keypoints.size(); ++i) EXPECT_EQ(fl.keypoints[i].pt, direct.keypoints[i].pt);

  const cv::Mat q = io::read_image_bgr(s.query(0, 1) + ".png");
  const match::HomographyResult h_fresh = match::estimate_homography(q, ref.bgr, o),
                                h_shared = match::estimate_homography(q, prepared.features(o), o);
  EXPECT_EQ(h_fresh.inliers, h_shared.inliers);
  EXPECT_EQ(cv::norm(cv::Mat(h_fresh.H), cv::Mat(h_shared.H), cv::NORM_INF), 0.0);

  const match::PnpResult fresh = match::estimate_pnp_unknown_focal(q, ref, o),
                         shared = match::estimate_pnp_unknown_focal(q, prepared, o);
  ASSERT_TRUE(fresh.ok) << fresh.failure;
  ASSERT_TRUE(shared.ok) << shared.failure;
  EXPECT_EQ(fresh.inliers, shared.inliers);
  EXPECT_EQ(fresh.camera.K, shared.camera.K);
  EXPECT_EQ(fresh.camera.cam2world, shared.camera.cam2world);
}

// The true-camera check bench reports: given the true camera it measures it with the search's own
// matches and tests, and changes nothing in the search. The true camera of a view that registers is
// well supported and near the one found; the same camera moved 60 m sideways, which sees the same
// kind of streets, is supported only by chance.
TEST(PnpDem, TheTrueCameraCheckSeparatesTheTrueCameraFromANearbyWrongOneAndChangesNoResult) {
  const UrbanScene s(7);
  const recon::GeoReference ref = s.reference(0);
  const match::PreparedReference prepared(ref);
  const match::MatchOptions o;
  const cv::Mat q = io::read_image_bgr(s.query(0, 1) + ".png");
  camera::PinholeCamera truth = io::read_eval_npz(s.query(0, 1) + ".npz").camera();
  const match::PnpResult plain = match::estimate_pnp_unknown_focal(q, prepared, o),
                         checked = match::estimate_pnp_unknown_focal(q, prepared, o, &truth);
  ASSERT_TRUE(plain.ok) << plain.failure;
  ASSERT_TRUE(checked.ok) << checked.failure;
  EXPECT_FALSE(plain.true_camera.has_value());
  EXPECT_EQ(plain.camera.cam2world, checked.camera.cam2world);
  EXPECT_EQ(plain.camera.K, checked.camera.K);
  EXPECT_EQ(plain.inliers, checked.inliers);
  ASSERT_TRUE(checked.true_camera.has_value());
  const match::TrueCameraCheck& t = *checked.true_camera;
  std::printf("true camera: %d global inliers, %d guided (chance %.1f), render support %d (chance %.1f); found %.2f m off\n",
              t.global_inliers, t.guided_matches, t.guided_chance, t.render_support, t.render_chance, t.found_offset_m);
  EXPECT_NEAR(t.found_offset_m, (checked.camera.center() - truth.center()).norm(), 1e-9);
  EXPECT_LT(t.found_offset_m, 3.0);
  EXPECT_TRUE(t.passes_render_test);
  EXPECT_GE(t.render_support, 3 * std::max(1.0, t.render_chance));
  EXPECT_GE(t.guided_matches, 3 * t.guided_chance);
  EXPECT_GE(t.global_inliers, o.min_inliers);

  // 60 m along the camera's x axis (level, sideways).
  camera::PinholeCamera moved = truth;
  moved.cam2world.topRightCorner<3, 1>() += 60 * truth.rotation().col(0);
  const match::PnpResult off = match::estimate_pnp_unknown_focal(q, prepared, o, &moved);
  ASSERT_TRUE(off.true_camera.has_value());
  const match::TrueCameraCheck& w = *off.true_camera;
  std::printf("moved 60 m: %d global inliers, %d guided (chance %.1f), render support %d (chance %.1f)\n",
              w.global_inliers, w.guided_matches, w.guided_chance, w.render_support, w.render_chance);
  EXPECT_FALSE(w.passes_render_test);
  EXPECT_LT(w.global_inliers, 6);
  EXPECT_LT(w.guided_matches, 2 * std::max(1.0, w.guided_chance));
  EXPECT_NEAR(w.found_offset_m, 60.0, 3.0);  // the found camera is the true one

  camera::PinholeCamera small = truth;
  small.width /= 2;
  EXPECT_THROW(match::estimate_pnp_unknown_focal(q, prepared, o, &small), Error);
}

