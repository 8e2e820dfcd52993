// SkyReg formats: the real Chicago frame, frame NPZ geometry, prediction layouts and bad input.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>

#include "skyreg/camera/rotation.hpp"
#include "skyreg/core/error.hpp"
#include "test_util.hpp"
#include "skyreg/io/skyreg_folder.hpp"
#include "skyreg/io/skyreg_formats.hpp"

using namespace skyreg;
using namespace skyreg::io;
namespace fs = std::filesystem;

using skyreg::test::error_of;

namespace {
const std::string kReal = std::string(SKYREG_TEST_DATA) + "/skyreg_real/chicago_frame_000496.npz";
std::string tmp(const std::string& name) { return skyreg::test::temp_path("fmt", name); }
FrameNpz sample_frame() {
  FrameNpz f;
  f.depth = Raster<double>(24, 32, 120.0);
  for (int v = 0; v < 24; ++v)
    for (int u = 0; u < 32; ++u) f.depth(v, u) = 100 + u + 2 * v;
  f.depth(3, 4) = 0;
  f.depth(5, 6) = NAN;
  f.fov_vertical_deg = 40;
  f.pos_ecef = geo::EarthModel::sphere().to_ecef({41.88, -87.63, 300});
  f.rot_euler_xyz_deg = {25, -140, 60};
  return f;
}
}  // namespace

TEST(RealFixture, GpsKAndCam2worldAgreeOnTheSphere) {
  const EvalNpz e = read_eval_npz(kReal);
  EXPECT_EQ(e.gps.rows(), 1080);
  EXPECT_EQ(e.gps.cols(), 1920);
  EXPECT_EQ(e.mean_earth_radius_m, 6371008.8);
  EXPECT_EQ(e.camera().problem(), "");
  const ReprojectionCheck s = check_reprojection(e.gps, e.camera(), geo::EarthModel::sphere(), 2);
  EXPECT_GT(s.checked, 500000u);
  EXPECT_EQ(s.behind, 0u);
  EXPECT_LT(s.median_px, 5.0);  // float32 storage explains the few pixels (tests/data/skyreg_real README: 3.4 px)
  EXPECT_LT(s.p95_px, 12.0);
}

TEST(RealFixture, Wgs84IsInconsistentForThisFile) {
  const EvalNpz e = read_eval_npz(kReal);
  const ReprojectionCheck w = check_reprojection(e.gps, e.camera(), geo::EarthModel::wgs84(), 8);
  // On WGS84 the same lat/lon/alt land kilometres away: behind the camera or thousands of pixels off.
  EXPECT_TRUE(w.behind == w.checked || w.median_px > 1000) << w.median_px << " " << w.behind;
}

TEST(FrameNpz, WriteReadRoundTripAndGpsMatchesCameraUnprojection) {
  const FrameNpz f = sample_frame();
  const std::string p = tmp("frame.npz");
  write_frame_npz(p, f);
  const FrameNpz g = read_frame_npz(p);
  EXPECT_EQ(g.width(), 32);
  EXPECT_EQ(g.fov_vertical_deg, 40);
  EXPECT_EQ(g.pos_ecef, f.pos_ecef);
  const auto earth = geo::EarthModel::sphere();
  const LatLonMap m = gps_from_frame(g, earth);
  EXPECT_FALSE(m.valid(3, 4));
  EXPECT_FALSE(m.valid(5, 6));
  const camera::PinholeCamera cam = g.camera();
  for (int v = 0; v < 24; v += 5)
    for (int u = 0; u < 32; u += 7) {
      if (!m.valid(v, u)) continue;
      const Eigen::Vector3d X = earth.to_ecef({m.lat(v, u), m.lon(v, u), m.alt(v, u)});
      EXPECT_NEAR((X - cam.unproject(u, v, g.depth(v, u))).norm(), 0, 1e-6);
      const auto px = cam.project(X);
      ASSERT_TRUE(px);
      EXPECT_NEAR(px->x(), u, 1e-6);  // pixel (u, v) is the centre of column u, row v
      EXPECT_NEAR(px->y(), v, 1e-6);
    }
}

TEST(FrameNpz, BadFramesAreRefusedWithTheFileName) {
  FrameNpz f = sample_frame();
  f.fov_vertical_deg = NAN;
  write_frame_npz(tmp("nan_fov.npz"), f);
  EXPECT_NE(error_of([] { read_frame_npz(tmp("nan_fov.npz")); }).find("nan_fov.npz: fov_vertical"), std::string::npos);
  f = sample_frame();
  f.pos_ecef.x() = INFINITY;
  write_frame_npz(tmp("inf_pos.npz"), f);
  EXPECT_NE(error_of([] { read_frame_npz(tmp("inf_pos.npz")); }).find("pos_ecef contains NaN"), std::string::npos);
  NpzWriter w(tmp("mismatch.npz"));
  w.add("depth", NdArray(DType::F32, {4, 5}));
  w.add("width", NdArray::scalar(6));
  w.add("height", NdArray::scalar(4));
  w.add("fov_vertical", NdArray::scalar(30));
  w.add("pos_ecef", NdArray(DType::F64, {3}));
  w.add("rot_euler_xyz_deg", NdArray(DType::F64, {3}));
  w.close();
  EXPECT_NE(error_of([] { read_frame_npz(tmp("mismatch.npz")); }).find("does not match height/width"),
            std::string::npos);
  NpzWriter w2(tmp("nokeys.npz"));
  w2.add("depth", NdArray(DType::F32, {4, 5}));
  w2.close();
  EXPECT_NE(error_of([] { read_frame_npz(tmp("nokeys.npz")); }).find("missing array 'fov_vertical'"),
            std::string::npos);
}

TEST(Prediction, EveryLayoutAndMaskRule) {
  Raster<double> lat(2, 3, 41.0), lon(2, 3, -87.0);
  lat(0, 1) = NAN;
  {
    NpzWriter w(tmp("p_latlon.npz"));
    w.add("lat", NdArray::from_raster(lat));
    w.add("lon", NdArray::from_raster(lon));
    w.close();
    const LatLonMap m = read_prediction_npz(tmp("p_latlon.npz"));
    EXPECT_EQ(m.valid.data, (Buffer<uint8_t>{1, 0, 1, 1, 1, 1}));  // finite lat & lon
  }
  {
    NpzWriter w(tmp("p_gps.npz"));
    NdArray g(DType::F32, {2, 3, 3});
    for (int i = 0; i < 6; ++i) { g.data<float>()[3 * i] = 10.f + i; g.data<float>()[3 * i + 1] = 20.f + i; }
    w.add("gps", g);
    NdArray valid(DType::U8, {2, 3});
    valid.bytes = {1, 1, 0, 0, 1, 1};
    w.add("valid", valid);
    w.close();
    const LatLonMap m = read_prediction_npz(tmp("p_gps.npz"));
    EXPECT_EQ(m.lat(1, 2), 15.0);
    EXPECT_EQ(m.lon(0, 1), 21.0);
    EXPECT_EQ(m.valid.data, (Buffer<uint8_t>{1, 1, 0, 0, 1, 1}));
  }
  {
    NpzWriter w(tmp("p_bad.npz"));
    w.add("latitude", NdArray::from_raster(lat));
    w.close();
    EXPECT_NE(error_of([] { read_prediction_npz(tmp("p_bad.npz")); }).find("no lat/lon"), std::string::npos);
  }
  {
    NpzWriter w(tmp("p_shape.npz"));
    w.add("lat_deg", NdArray::from_raster(lat));
    w.add("lon_deg", NdArray::from_raster(Raster<double>(3, 2, 1.0)));
    w.close();
    EXPECT_NE(error_of([] { read_prediction_npz(tmp("p_shape.npz")); }).find("shapes differ"), std::string::npos);
  }
}

TEST(EvalNpz, WriteReadRoundTrip) {
  EvalNpz e = read_eval_npz(kReal);
  const std::string p = tmp("eval_rt.npz");
  write_eval_npz(p, e);
  const EvalNpz g = read_eval_npz(p);
  EXPECT_EQ(g.gps.lat.data, e.gps.lat.data);
  EXPECT_EQ(g.gps.valid.data, e.gps.valid.data);
  EXPECT_EQ(g.K, e.K);
  EXPECT_EQ(g.cam2world, e.cam2world);
}

TEST(SkyRegFolder, PairsImagesAndAnnotationsByStem) {
  const fs::path root = fs::path(tmp("dataset")) / "SkyReg-Suburban" / "scene1";
  for (const char* d : {"GT_Images", "GT_NPZ", "GT_Sat_Images", "GT_Sat_NPZ"}) fs::create_directories(root / d);
  write_frame_npz((root / "GT_NPZ" / "frame_000001.npz").string(), sample_frame());
  write_frame_npz((root / "GT_NPZ" / "frame_000002.npz").string(), sample_frame());
  std::ofstream(root / "GT_Images" / "frame_000001.png") << "x";
  write_frame_npz((root / "GT_Sat_NPZ" / "sat_0.npz").string(), sample_frame());
  const auto scenes = scan_skyreg_dataset(tmp("dataset"));
  ASSERT_EQ(scenes.size(), 1u);
  ASSERT_EQ(scenes[0].queries.size(), 2u);
  EXPECT_NE(scenes[0].queries[0].image_path, "");
  EXPECT_EQ(scenes[0].queries[1].image_path, "");
  ASSERT_EQ(scenes[0].references.size(), 1u);
  EXPECT_EQ(scenes[0].references[0].name, "sat_0");
  EXPECT_THROW(scan_skyreg_scene(tmp("dataset")), skyreg::Error);
}
