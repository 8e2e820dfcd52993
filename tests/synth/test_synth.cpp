// Synthetic benchmark: exact, self-consistent ground truth, real parallax, determinism, bad input.
#include <gtest/gtest.h>

#include <array>
#include <filesystem>
#include <map>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "skyreg/camera/rotation.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/eval/protocol.hpp"
#include "skyreg/geo/distance.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/synth/cameras.hpp"
#include "skyreg/synth/generator.hpp"
#include "skyreg/synth/render.hpp"
#include "skyreg/synth/sensor.hpp"
#include "skyreg/synth/texture.hpp"
#include "test_util.hpp"

using namespace skyreg;
using namespace skyreg::synth;
namespace fs = std::filesystem;

namespace {
struct Fixture {
  World world;
  Renderer renderer;
  RenderedView view;
  OrthoTile tile;
  Fixture(const std::string& preset, uint64_t seed, int w = 160, int h = 120)
      : world(preset_by_name(preset), seed, locations()[seed % locations().size()]),
        renderer(world, geo::EarthModel::sphere()) {
    std::mt19937_64 rng(seed);
    const Pose p = urban_drone_pose(world, renderer.scene(), rng);
    Eigen::Matrix3d K;
    K << w * 0.67, 0, (w - 1) / 2.0, 0, w * 0.67, (h - 1) / 2.0, 0, 0, 1;
    view = renderer.render(renderer.camera_from_enu(p.center, p.cam_to_enu, K, w, h), drone_lighting(seed), 1);
    tile = renderer.render_tile(int(world.preset().tile_m / 2), satellite_lighting(seed), 1);
  }
};

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + long(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// Tile pixel coordinates (centre convention) of a lat/lon.
cv::Point2d tile_pixel(const OrthoTile& t, double lat, double lon) {
  return {(lon - t.lon_left) / t.dlon - 0.5, (t.lat_top - lat) / t.dlat - 0.5};
}

// Median geodetic error of the best homography fitted to the GT query->tile correspondences.
double homography_error_m(const Fixture& f) {
  std::vector<cv::Point2f> q, r;
  std::vector<std::pair<int, int>> px;
  for (int v = 0; v < f.view.gps.rows(); v += 2)
    for (int u = 0; u < f.view.gps.cols(); u += 2) {
      if (!f.view.gps.valid(v, u)) continue;
      const cv::Point2d t = tile_pixel(f.tile, f.view.gps.lat(v, u), f.view.gps.lon(v, u));
      q.emplace_back(float(u), float(v));
      r.emplace_back(float(t.x), float(t.y));
      px.emplace_back(u, v);
    }
  const cv::Mat H = cv::findHomography(q, r, cv::RANSAC, 2.0, cv::noArray(), 5000, 0.999);
  EXPECT_FALSE(H.empty());
  std::vector<cv::Point2f> mapped;
  cv::perspectiveTransform(q, mapped, H);
  std::vector<double> err;
  for (size_t i = 0; i < q.size(); ++i) {
    const double lat = f.tile.lat_top - (mapped[i].y + 0.5) * f.tile.dlat;
    const double lon = f.tile.lon_left + (mapped[i].x + 0.5) * f.tile.dlon;
    err.push_back(geo::haversine_m(f.view.gps.lat(px[i].second, px[i].first), f.view.gps.lon(px[i].second, px[i].first),
                                   lat, lon));
  }
  return median(err);
}
}  // namespace

TEST(Synth, ViewGroundTruthProjectsOntoThePixelGrid) {
  const Fixture f("demo", 3);
  const std::string p = test::temp_path("synth", "view.npz");
  io::EvalNpz e;
  e.gps = f.view.gps;
  e.K = f.view.camera.K;
  e.cam2world = f.view.camera.cam2world;
  io::write_eval_npz(p, e, true, &f.view.depth);
  const io::EvalNpz back = io::read_eval_npz(p);
  const auto c = io::check_reprojection(back.gps, back.camera(), geo::EarthModel::sphere(), 1);
  EXPECT_GT(c.checked, 15000u);
  EXPECT_EQ(c.behind, 0u);
  EXPECT_LT(c.median_px, 0.1);  // in fact ~1e-6 px: the points lie on their pixels' rays
  EXPECT_LT(c.p95_px, 0.1);
}

TEST(Synth, FrameNpzConventionReproducesTheRenderedGroundTruth) {
  // A frame NPZ keeps only depth, vertical FOV and the pose; SkyReg_Lib's reconstruction of lat/lon
  // from them must give back the renderer's own hits.
  World w(preset_by_name("suburban"), 4, locations()[0]);
  Renderer r(w, geo::EarthModel::sphere());
  std::mt19937_64 rng(4);
  const Pose p = suburban_drone_pose(w, r.scene(), rng);
  const int W = 120, H = 90;
  const double fov = 55, fy = (H / 2.0) / std::tan(fov * M_PI / 360);
  Eigen::Matrix3d K;
  K << fy, 0, W / 2.0, 0, fy, H / 2.0, 0, 0, 1;
  const RenderedView v = r.render(r.camera_from_enu(p.center, p.cam_to_enu, K, W, H), drone_lighting(4), 1);
  io::FrameNpz fr;
  fr.depth = v.depth;
  fr.fov_vertical_deg = fov;
  fr.pos_ecef = v.camera.center();
  fr.rot_euler_xyz_deg = camera::euler_xyz_intrinsic_deg_from_rotation(v.camera.rotation());
  const io::LatLonMap g = io::gps_from_frame(fr, geo::EarthModel::sphere());
  std::vector<double> err;
  for (size_t i = 0; i < g.lat.size(); ++i)
    if (v.gps.valid.data[i]) err.push_back(geo::haversine_m(g.lat.data[i], g.lon.data[i], v.gps.lat.data[i], v.gps.lon.data[i]));
  ASSERT_GT(err.size(), 5000u);
  EXPECT_LT(median(err), 1e-3);
  EXPECT_LT(*std::max_element(err.begin(), err.end()), 0.01);
}

TEST(Synth, TheTileSeesTheSamePointsAtTheSameLatLon) {
  // A drone pixel's ground-truth point, looked up at its lat/lon in the tile's surface model, has the
  // same altitude wherever the tile sees the same surface (everywhere but near walls).
  const Fixture f("demo", 5);
  std::vector<double> dz;
  for (size_t i = 0; i < f.view.gps.lat.size(); i += 3) {
    if (!f.view.gps.valid.data[i]) continue;
    const cv::Point2d t = tile_pixel(f.tile, f.view.gps.lat.data[i], f.view.gps.lon.data[i]);
    const int u = int(std::lround(t.x)), v = int(std::lround(t.y));
    if (u < 0 || v < 0 || u >= f.tile.width || v >= f.tile.height || !f.tile.gps.valid(v, u)) continue;
    dz.push_back(std::abs(f.tile.gps.alt(v, u) - f.view.gps.alt.data[i]));
  }
  ASSERT_GT(dz.size(), 2000u);
  EXPECT_LT(median(dz), 0.2);
}

TEST(Synth, UrbanParallaxDefeatsAHomographyAndFlatDoesNot) {
  const double urban = homography_error_m(Fixture("urban", 11, 200, 150));
  const double flat = homography_error_m(Fixture("flat", 12, 200, 150));
  EXPECT_GT(urban, 10.0);
  EXPECT_LT(flat, 0.5);
  std::printf("best-homography median error: urban %.2f m, flat %.3f m\n", urban, flat);
}

TEST(Synth, VehiclesMoveBetweenCapturesAndNothingElseDoes) {
  // On a 0.6 m grid over the whole world, captures 0 and 1: how many points carry a vehicle in each
  // and in both, on roads and in parking lots; and whether anything else changes colour, on the
  // ground (vehicle-free points included) or on roofs, walls and trees.
  const World w(preset_by_name("urban"), 42, locations()[0]);
  const Eigen::Vector3d cars[6] = {{0.75, 0.75, 0.75}, {0.05, 0.05, 0.06}, {0.55, 0.08, 0.06},
                                   {0.08, 0.15, 0.45}, {0.8, 0.78, 0.7},   {0.35, 0.38, 0.4}};
  auto is_car = [&](const Eigen::Vector3d& c) {
    for (const auto& k : cars)
      if ((c - k).norm() < 1e-12 || (c - 0.35 * k).norm() < 1e-12) return true;
    return false;
  };
  struct Counts { int a = 0, b = 0, both = 0; };
  Counts road, park;
  int other_changed = 0, other = 0;
  for (double x = -500; x < 500; x += 0.6)
    for (double y = -500; y < 500; y += 0.6) {
      raycast::Hit h;
      h.hit = true;
      h.point = Eigen::Vector3d(x, y, w.terrain_height(x, y));
      for (const Material m : {kTerrain, kRoof, kFacade, kPitchedRoof, kTree}) {
        h.material = material_code(m, uint32_t(std::abs(int(x)) % 7));
        const Eigen::Vector3d c0 = surface_albedo(w, h, 1, 0), c1 = surface_albedo(w, h, 1, 1);
        const Ground g = w.ground_at(x, y);
        const bool vehicles = m == kTerrain && (g == Ground::Road || g == Ground::Parking);
        const bool v0 = vehicles && is_car(c0), v1 = vehicles && is_car(c1);
        if (!v0 && !v1) {  // no vehicle in either capture: the same colour
          other_changed += (c0 - c1).norm() > 0;
          ++other;
        }
        if (!vehicles) continue;
        Counts& k = g == Ground::Road ? road : park;
        k.a += v0;
        k.b += v1;
        k.both += v0 && v1 && (c0 - c1).norm() == 0;
      }
    }
  std::printf("vehicle points: road %d/%d (%d same), parking %d/%d (%d same); %d other points\n", road.a, road.b,
              road.both, park.a, park.b, park.both, other);
  ASSERT_GT(other, 1000000);
  EXPECT_EQ(other_changed, 0);
  ASSERT_GT(road.a, 2000);
  ASSERT_GT(park.a, 2000);
  // Similar traffic density in both captures, but independent: overlap near chance (a*b/area would
  // be ~18% of a for roads); parked cars: about the half that stays.
  EXPECT_NEAR(double(road.b) / road.a, 1.0, 0.15);
  EXPECT_LT(double(road.both) / road.a, 0.15);
  EXPECT_GT(double(park.both) / park.a, 0.4);
  EXPECT_LT(double(park.both) / park.a, 0.75);
}

TEST(Synth, GeneratorDrawsVehiclesPerCaptureAndHonoursNoShadows) {
  SynthOptions o;
  o.preset = "urban";
  o.width = 96;
  o.height = 72;
  o.tile_px = 100;
  o.spp_side = 1;
  o.progress = false;
  auto generate = [&](bool move, bool shadows) {  // the folder of one synth run
    o.vehicles_move = move;
    o.shadows = shadows;
    o.out = test::temp_path("synth", "capture_" + std::to_string(move) + std::to_string(shadows));
    fs::remove_all(o.out);
    run_synth(o);
    return o.out + "/scene_000/";
  };
  const std::string moved_dir = generate(true, true), fixed_dir = generate(false, true);
  const cv::Mat moved = io::read_image_bgr(moved_dir + "queries/query_000.png"),
                fixed = io::read_image_bgr(fixed_dir + "queries/query_000.png");
  EXPECT_GT(cv::norm(moved, fixed, cv::NORM_L1), 0.0);  // the drone capture has other vehicles
  EXPECT_EQ(cv::norm(io::read_image_bgr(moved_dir + "reference/tile.png"),
                     io::read_image_bgr(fixed_dir + "reference/tile.png"), cv::NORM_INF),
            0.0);  // the reference is capture 0 either way
  EXPECT_EQ(io::read_json(fixed_dir + "../manifest.json")["vehicles_move"], false);
  const cv::Mat lit = io::read_image_bgr(generate(false, false) + "queries/query_000.png");
  EXPECT_GT(cv::norm(lit, fixed, cv::NORM_L1), 0.0);  // --no-shadows reaches the renderer
}

TEST(Synth, SameSeedSameImagesOtherSeedOtherImages) {
  const Fixture a("demo", 21, 96, 72), b("demo", 21, 96, 72), c("demo", 22, 96, 72);
  EXPECT_EQ(cv::norm(a.view.bgr, b.view.bgr, cv::NORM_INF), 0.0);
  EXPECT_EQ(a.view.gps.lat.data, b.view.gps.lat.data);
  EXPECT_GT(cv::norm(a.view.bgr, c.view.bgr, cv::NORM_L1), 0.0);
}

TEST(Synth, GeneratorWritesConsistentFilesAndRefusesBadOptions) {
  SynthOptions o;
  o.preset = "demo";
  o.views = 2;
  o.width = 96;
  o.height = 72;
  o.tile_px = 100;
  o.progress = false;
  o.out = test::temp_path("synth", "gen");
  fs::remove_all(o.out);
  const SynthSummary s = run_synth(o);
  EXPECT_EQ(s.views, 2);
  EXPECT_GT(s.rays, 96u * 72u * 2u);
  const auto m = io::read_json(o.out + "/manifest.json");
  ASSERT_EQ(m["pairs"].size(), 2u);
  for (const auto& pair : m["pairs"]) {
    const io::LatLonMap gt = io::read_ground_truth_npz(o.out + "/" + pair["query"].get<std::string>(),
                                                       geo::EarthModel::sphere());
    EXPECT_EQ(eval::evaluate_dense(gt, gt).median_m, 0.0);
    EXPECT_TRUE(fs::exists(o.out + "/" + pair["reference"].get<std::string>()));
  }
  SynthOptions bad = o;
  bad.preset = "moon";
  EXPECT_NE(test::error_of([&] { run_synth(bad); }).find("unknown preset 'moon'"), std::string::npos);
  bad = o;
  bad.width = 0;
  EXPECT_NE(test::error_of([&] { run_synth(bad); }).find("--size"), std::string::npos);
  bad = o;
  bad.out = "/proc/no_such_place/out";
  EXPECT_NE(test::error_of([&] { run_synth(bad); }).find("cannot create folder"), std::string::npos);
}

TEST(Synth, ALargerSatelliteSizeIsTheSameCameraWithFinerPixels) {
  SynthOptions o;
  o.preset = "suburban";
  o.views = 1;
  o.width = 64;
  o.height = 48;
  o.spp_side = 1;
  o.progress = false;
  auto generate = [&](int sat_w, int sat_h) {  // the scene folder of one run
    o.sat_width = sat_w;
    o.sat_height = sat_h;
    o.out = test::temp_path("synth", "sat_" + std::to_string(sat_w));
    fs::remove_all(o.out);
    run_synth(o);
    return o.out + "/scene_000/";
  };
  const std::string plain = generate(0, 0), fine = generate(192, 144);
  const io::FrameNpz a = io::read_frame_npz(plain + "GT_Sat_NPZ/sat_000.npz"),
                     b = io::read_frame_npz(fine + "GT_Sat_NPZ/sat_000.npz");
  EXPECT_EQ(a.width(), 64);  // the default is the drone views' size
  EXPECT_EQ(b.width(), 192);
  EXPECT_EQ(b.height(), 144);
  EXPECT_EQ(io::read_image_bgr(fine + "GT_Sat_Images/sat_000.png").cols, 192);
  EXPECT_EQ(a.fov_vertical_deg, b.fov_vertical_deg);
  EXPECT_EQ(a.pos_ecef, b.pos_ecef);
  EXPECT_EQ(a.rot_euler_xyz_deg, b.rot_euler_xyz_deg);
  EXPECT_NEAR(b.camera().K(0, 0), 3 * a.camera().K(0, 0), 1e-9 * b.camera().K(0, 0));
  // The principal ray (pixel (W/2, H/2) in this format) sees the same point in both.
  EXPECT_NEAR(a.depth(24, 32) / b.depth(72, 96), 1.0, 1e-4);
  // The drone views are untouched.
  EXPECT_EQ(cv::norm(io::read_image_bgr(plain + "GT_Images/drone_000.png"),
                     io::read_image_bgr(fine + "GT_Images/drone_000.png"), cv::NORM_INF),
            0.0);
  EXPECT_EQ(io::read_json(o.out + "/manifest.json")["satellite_size"], nlohmann::json({192, 144}));
  EXPECT_FALSE(io::read_json(plain + "../manifest.json").contains("satellite_size"));  // as before the option
  o.sat_width = 8;
  EXPECT_NE(test::error_of([&] { run_synth(o); }).find("--sat-size"), std::string::npos);
  o.sat_width = 192;
  o.sat_height = 0;  // half given
  EXPECT_NE(test::error_of([&] { run_synth(o); }).find("--sat-size"), std::string::npos);
}

namespace {
double laplacian_energy(const cv::Mat& bgr) {
  cv::Mat g, l;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  cv::Laplacian(g, l, CV_32F);
  return cv::mean(l.mul(l))[0];
}
}  // namespace

TEST(Synth, AWebSensorRecordsTheSameSceneBlurredRecolouredAndCompressed) {
  const Fixture f("urban", 5, 64, 48);
  const cv::Mat& tile = f.tile.bgr;
  EXPECT_EQ(cv::norm(apply_satellite_sensor(tile, satellite_sensor_by_name("ideal"), 1), tile, cv::NORM_INF), 0.0);
  const SatelliteSensor web = satellite_sensor_by_name("web");
  const cv::Mat a = apply_satellite_sensor(tile, web, 1), b = apply_satellite_sensor(tile, web, 1),
                c = apply_satellite_sensor(tile, web, 2);
  ASSERT_EQ(a.size(), tile.size());
  ASSERT_EQ(a.type(), CV_8UC3);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);  // deterministic in the seed
  EXPECT_GT(cv::norm(a, c, cv::NORM_L1), 0.0);   // another scene, another mosaic and noise
  // Blurred: less fine detail than the rendering, though the sensor adds noise.
  EXPECT_LT(laplacian_energy(a), 0.8 * laplacian_energy(tile));
  // Still the same scene: the grey levels correlate strongly, brightness moves by a little.
  cv::Mat ga, gt;
  cv::cvtColor(a, ga, cv::COLOR_BGR2GRAY);
  cv::cvtColor(tile, gt, cv::COLOR_BGR2GRAY);
  cv::Mat ncc;
  cv::matchTemplate(ga, gt, ncc, cv::TM_CCOEFF_NORMED);
  EXPECT_GT(ncc.at<float>(0, 0), 0.8);
  EXPECT_LT(ncc.at<float>(0, 0), 0.995);
  EXPECT_NEAR(cv::mean(ga)[0] / cv::mean(gt)[0], 1.0, 0.25);
  // Each stage acts alone: only JPEG, only blur.
  SatelliteSensor jpeg;
  jpeg.jpeg_quality = 50;
  const cv::Mat j = apply_satellite_sensor(tile, jpeg, 1);
  EXPECT_GT(cv::norm(j, tile, cv::NORM_L1), 0.0);
  EXPECT_LT(cv::norm(j, tile, cv::NORM_L1) / double(tile.total() * 3), 12.0);
  SatelliteSensor blur;
  blur.blur_px = 1.0;
  EXPECT_LT(laplacian_energy(apply_satellite_sensor(tile, blur, 1)), 0.5 * laplacian_energy(tile));
  EXPECT_NE(test::error_of([] { satellite_sensor_by_name("film"); }).find("use ideal or web"), std::string::npos);
  EXPECT_NE(test::error_of([&] { apply_satellite_sensor(cv::Mat(4, 4, CV_8U), web, 1); }).find("8-bit colour"),
            std::string::npos);
  // The smallest images keep a smooth field (one cell) rather than pixel noise.
  const cv::Mat tiny(16, 16, CV_8UC3, cv::Scalar(120, 120, 120));
  SatelliteSensor field_only;
  field_only.radiometry = 0.3;
  const cv::Mat t = apply_satellite_sensor(tiny, field_only, 3);
  cv::Mat grey, step;
  cv::cvtColor(t, grey, cv::COLOR_BGR2GRAY);
  cv::absdiff(grey.colRange(1, 16), grey.colRange(0, 15), step);
  double lo = 0, hi = 0, max_step = 0;
  cv::minMaxLoc(grey, &lo, &hi);
  cv::minMaxLoc(step, nullptr, &max_step);
  EXPECT_GT(hi - lo, 20.0);                  // the field is there
  EXPECT_LT(max_step, 0.25 * (hi - lo));     // and changes over several pixels
}

namespace {
// One tiny view per scene, quickly: for tests of what changes between two generated sets.
SynthOptions tiny_set_options() {
  SynthOptions o;
  o.views = 1;
  o.width = 64;
  o.height = 48;
  o.tile_px = 80;
  o.spp_side = 1;
  o.progress = false;
  return o;
}
}  // namespace

TEST(Synth, TheSatelliteSensorChangesTheReferenceImageAndNothingElse) {
  SynthOptions o = tiny_set_options();
  auto generate = [&](const std::string& preset, const std::string& sensor) {  // the scene folder
    o.preset = preset;
    o.satellite_sensor = satellite_sensor_by_name(sensor);
    o.out = test::temp_path("synth", "sensor_" + preset + "_" + sensor);
    fs::remove_all(o.out);
    run_synth(o);
    return o.out + "/scene_000/";
  };
  const std::string ideal = generate("urban", "ideal"), web = generate("urban", "web");
  for (const char* same : {"queries/query_000.png", "queries/query_000.npz", "reference/dsm.tif",
                           "reference/tile_gps.npz"})
    EXPECT_EQ(read_text_file(ideal + same), read_text_file(web + same)) << same;
  const cv::Mat ti = io::read_image_bgr(ideal + "reference/tile.png"), tw = io::read_image_bgr(web + "reference/tile.png");
  EXPECT_GT(cv::norm(ti, tw, cv::NORM_L1), 0.0);
  EXPECT_EQ(cv::norm(io::read_image_bgr(web + "reference/tile.tif"), tw, cv::NORM_INF), 0.0);  // one image, two files
  EXPECT_EQ(io::read_json(web + "../manifest.json")["satellite_sensor"]["name"], "web");
  EXPECT_FALSE(io::read_json(ideal + "../manifest.json").contains("satellite_sensor"));  // as before the option
  const std::string sub_ideal = generate("suburban", "ideal"), sub_web = generate("suburban", "web");
  for (const char* same : {"GT_Images/drone_000.png", "GT_NPZ/drone_000.npz", "GT_Sat_NPZ/sat_000.npz"})
    EXPECT_EQ(read_text_file(sub_ideal + same), read_text_file(sub_web + same)) << same;
  EXPECT_GT(cv::norm(io::read_image_bgr(sub_ideal + "GT_Sat_Images/sat_000.png"),
                     io::read_image_bgr(sub_web + "GT_Sat_Images/sat_000.png"), cv::NORM_L1),
            0.0);
  EXPECT_EQ(io::read_json(sub_web + "../manifest.json")["satellite_sensor"]["jpeg_quality"], 85);
}

// The reference at another epoch: on the same world, season changes grass, trees and the
// pavement's weathering but no facade; years also re-covers some roofs and wears more markings; the
// drone's capture and every ground truth file stay byte for byte the same epoch's.
TEST(Synth, AnEpochGapChangesTheReferencesAppearanceAndNothingElse) {
  const World w(preset_by_name("urban"), 42, locations()[0]);
  const EpochGap season = epoch_gap_by_name("season"), years = epoch_gap_by_name("years");
  std::map<std::string, std::array<int, 3>> changed;  // class -> points, changed by season, by years
  for (double x = -400; x < 400; x += 1.3)
    for (double y = -400; y < 400; y += 1.3) {
      raycast::Hit h;
      h.hit = true;
      h.point = Eigen::Vector3d(x, y, w.terrain_height(x, y));
      for (const Material m : {kTerrain, kRoof, kFacade, kPitchedRoof, kTree}) {
        h.material = material_code(m, uint32_t(std::abs(int(x / 20))) % 50);
        const Ground g = w.ground_at(x, y);
        std::string cls = m == kTerrain ? "ground" : m == kFacade ? "facade" : m == kTree ? "tree" : "roof";
        if (m == kTerrain && g == Ground::Grass) cls = "grass";
        if (m == kTerrain && (g == Ground::Marking || g == Ground::ParkingLine)) cls = "marking";
        if (m == kTerrain && g == Ground::Parking) cls = "parking";
        // Capture 2: the reference at another epoch (its cars drawn afresh, kept as the gap says).
        const Eigen::Vector3d same = surface_albedo(w, h, 1, 0), s = surface_albedo(w, h, 1, 0, season),
                              yr = surface_albedo(w, h, 1, 0, years);
        auto& c = changed[cls];
        ++c[0];
        c[1] += (s - same).norm() > 1e-9;
        c[2] += (yr - same).norm() > 1e-9;
      }
    }
  const auto share = [&](const std::string& cls, int k) { return double(changed[cls][k]) / changed[cls][0]; };
  for (const auto& [cls, c] : changed)
    std::printf("%-8s %7d points: season changed %.2f, years %.2f\n", cls.c_str(), c[0], share(cls, 1), share(cls, 2));
  EXPECT_GT(share("grass", 1), 0.99);
  EXPECT_GT(share("tree", 1), 0.99);
  EXPECT_EQ(share("facade", 1), 0.0);

  EXPECT_EQ(share("facade", 2), 0.0);
  EXPECT_NEAR(share("roof", 2), years.roofs_recoloured, 0.15);  // per roof variant, 50 of them
  EXPECT_NEAR(share("marking", 2), years.markings_worn, 0.1);
  EXPECT_LT(share("marking", 1), share("marking", 2));
  EXPECT_GT(share("ground", 1), 0.8);  // the pavement's stains and patches weathered
  EXPECT_GT(share("ground", 2), 0.8);

  SynthOptions o = tiny_set_options();
  o.preset = "urban";
  auto generate = [&](const std::string& gap) {
    o.epoch_gap = epoch_gap_by_name(gap);
    o.out = test::temp_path("synth", "epoch_" + gap);
    fs::remove_all(o.out);
    run_synth(o);
    return o.out + "/scene_000/";
  };
  const std::string none = generate("none"), yrs = generate("years");
  for (const char* same : {"queries/query_000.png", "queries/query_000.npz", "reference/dsm.tif", "reference/tile_gps.npz"})
    EXPECT_EQ(read_text_file(none + same), read_text_file(yrs + same)) << same;
  EXPECT_GT(cv::norm(io::read_image_bgr(none + "reference/tile.png"), io::read_image_bgr(yrs + "reference/tile.png"),
                     cv::NORM_L1),
            0.0);
  EXPECT_EQ(io::read_json(yrs + "../manifest.json")["epoch_gap"]["name"], "years");
  EXPECT_FALSE(io::read_json(none + "../manifest.json").contains("epoch_gap"));  // as before the option
  EXPECT_NE(test::error_of([] { epoch_gap_by_name("decade"); }).find("use none, season or years"), std::string::npos);
}
