// `skyreg model run|info` and the learned backbone through `register` and `bench`, as users run them.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>

#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/io/safetensors.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {
const std::string kDir = std::string(SKYREG_TEST_DATA) + "/mast3r_tiny/";

struct Result {
  int code = 0;
  std::string out, err;
};
Result run(const std::string& args) {
  const fs::path dir = test::scratch_dir("skyreg_cli_model");
  const std::string o = (dir / "stdout").string(), e = (dir / "stderr").string();
  const int rc = std::system((std::string(SKYREG_BINARY) + " " + args + " > " + o + " 2> " + e).c_str());
  auto slurp = [](const std::string& p) {
    std::FILE* f = std::fopen(p.c_str(), "rb");
    std::string s;
    for (int c; f && (c = std::fgetc(f)) != EOF;) s += char(c);
    if (f) std::fclose(f);
    return s;
  };
  return {WEXITSTATUS(rc), slurp(o), slurp(e)};
}
fs::path scratch() {
  return test::scratch_dir("skyreg_cli_model");
}
}  // namespace

TEST(CliModel, RunReproducesTheReferenceFixtureAndInfoDescribesIt) {
  const fs::path out = scratch() / "out.safetensors";
  Result r = run("model run --weights " + kDir + "weights.safetensors --inputs " + kDir + "io.safetensors --out " +
                 out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const io::SafetensorsReader got(out.string()), want(kDir + "io.safetensors");
  for (const std::string& k : want.keys()) {
    if (k == "img1" || k == "img2") continue;
    ASSERT_TRUE(got.has(k)) << k;
    const std::vector<double> a = got.read(k).to_f64(), b = want.read(k).to_f64();
    ASSERT_EQ(a.size(), b.size()) << k;
    double worst = 0;
    for (size_t i = 0; i < a.size(); ++i) worst = std::max(worst, std::abs(a[i] - b[i]) - 1e-4 * std::abs(b[i]));
    EXPECT_LE(worst, 1e-4) << k;
  }
  r = run("model info --weights " + kDir + "weights.safetensors");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("parameters     4499336"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("stored as F16"), std::string::npos) << r.out;
  // Bad input: one error line, exit 1.
  r = run("model run --weights " + kDir + "io.safetensors --inputs " + kDir + "io.safetensors --out " + out.string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("says no model configuration"), std::string::npos) << r.err;
  r = run("model run --weights " + kDir + "weights.safetensors --inputs " + kDir + "weights.safetensors --out " +
          out.string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("no tensor 'img1'"), std::string::npos) << r.err;
  r = run("model run --weights " + kDir + "weights.safetensors --inputs " + kDir + "io.safetensors --device cuda --out " +
          out.string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("CUDA"), std::string::npos) << r.err;
}

TEST(CliModel, TheMast3rBackboneRunsInRegisterAndBench) {
  const fs::path d = scratch() / "demo", out = scratch() / "reg";
  Result r = run("synth -q --preset demo --views 2 --size 128x96 --tile-px 160 --seed 5 --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string q = (d / "scene_000/queries/query_000.png").string(), ref = (d / "scene_000/reference").string();
  // Random tiny weights give meaningless points: the registration may fail, but cleanly, and says why.
  r = run("register --query " + q + " --reference " + ref + "/tile.tif --dem " + ref +
          "/dsm.tif --method pointmap-anchored --backbone mast3r --weights " + kDir + "weights.safetensors --out " +
          out.string());
  EXPECT_TRUE(r.code == 0 || r.code == 1) << r.err;
  const auto s = io::read_json((out / "summary.json").string());
  EXPECT_EQ(s["backbone"].get<std::string>(), "mast3r");
  EXPECT_TRUE(s["timings"].contains("backbone_s"));
  if (r.code == 1) {
    EXPECT_NE(r.err.find("registration failed"), std::string::npos) << r.err;
  }
  r = run("register --query " + q + " --reference " + ref + "/tile.tif --dem " + ref +
          "/dsm.tif --method pointmap --backbone mast3r --out " + out.string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("needs --weights"), std::string::npos) << r.err;
  r = run("bench -q --data " + d.string() + " --split demo --methods pointmap-anchored --backbone mast3r --weights " +
          kDir + "weights.safetensors --out " + (scratch() / "bench").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(scratch() / "bench/pointmap-anchored/eval.json"));
}

// --detector aliked-n16rot through the plugin: a query cut from the reference tile and turned a
// quarter (as a drone flying east sees a north-up map) registers by homography, the query turned
// back by the default turns; without its weights the detector says where it looked, in one line.
TEST(CliModel, TheLearnedDetectorRegistersATurnedViewAndNamesMissingWeights) {
  const fs::path d = scratch() / "aliked", out = scratch() / "aliked_reg";
  Result r = run("synth -q --preset flat --views 1 --size 128x96 --tile-px 400 --seed 9 --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string ref = (d / "scene_000/reference").string();
  const cv::Mat tile = io::read_image_bgr(ref + "/tile.png");
  cv::Mat query;
  cv::rotate(tile(cv::Rect(100, 120, 240, 180)), query, cv::ROTATE_90_COUNTERCLOCKWISE);
  const std::string q = (scratch() / "turned_crop.png").string();
  io::write_image(q, query);
  const std::string args = "register --query " + q + " --reference " + ref + "/tile.tif --dem " + ref +
                           "/dsm.tif --method homography --detector aliked-n16rot --out " + out.string();
  r = run(args);
  ASSERT_EQ(r.code, 0) << r.err;
  const auto s = io::read_json((out / "summary.json").string());
  EXPECT_EQ(s["detector"].get<std::string>(), "aliked-n16rot");
  EXPECT_GE(s["inliers"].get<int>(), 40);
  // The query's top-left pixel is the crop's top-right one: tile pixel (339, 120).
  const io::NpzReader got((out / "latlon.npz").string()), want(ref + "/tile_gps.npz");
  const Raster<double> lat = got.read_raster_f64("lat_deg"), lon = got.read_raster_f64("lon_deg");
  const Raster<double> lat0 = want.read_raster_f64("lat_deg"), lon0 = want.read_raster_f64("lon_deg");
  const double north_m = (lat(0, 0) - lat0(120, 339)) * 111195, east_m = (lon(0, 0) - lon0(120, 339)) * 111195 *
                                                                          std::cos(lat0(120, 339) * M_PI / 180);
  EXPECT_LT(std::hypot(north_m, east_m), 3.0) << north_m << " m north, " << east_m << " m east";

  setenv("SKYREG_MODELS", "/nonexistent", 1);
  r = run(args);
  unsetenv("SKYREG_MODELS");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("needs its weights at /nonexistent/aliked/aliked-n16rot.pth"), std::string::npos) << r.err;

  // SIFT's keypoints with HardTFeat's descriptors, alone and with SIFT's own: rotation invariant,
  // no turns, the ratio test.
  for (const std::string detector : {"sift-hardtfeat", "sift+sift-hardtfeat"}) {
    std::string a = args;
    a.replace(a.find("aliked-n16rot"), std::string("aliked-n16rot").size(), detector);
    r = run(a);
    ASSERT_EQ(r.code, 0) << r.err;
    const auto h = io::read_json((out / "summary.json").string());
    EXPECT_EQ(h["detector"].get<std::string>(), detector);
    EXPECT_EQ(h["matching"].get<std::string>(), detector == "sift-hardtfeat" ? "ratio" : "ratio+ratio");
    EXPECT_FALSE(h.contains("query_rotations_deg")) << h.dump();
    EXPECT_GE(h["inliers"].get<int>(), 40) << detector;
    const io::NpzReader g((out / "latlon.npz").string());
    const Raster<double> la = g.read_raster_f64("lat_deg"), lo = g.read_raster_f64("lon_deg");
    EXPECT_LT(std::hypot((la(0, 0) - lat0(120, 339)) * 111195,
                         (lo(0, 0) - lon0(120, 339)) * 111195 * std::cos(lat0(120, 339) * M_PI / 180)),
              3.0)
        << detector;
  }
  std::string binary = args;
  binary.replace(binary.find("aliked-n16rot"), std::string("aliked-n16rot").size(), "sift+orb");
  r = run(binary);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("orb's are binary"), std::string::npos) << r.err;
}
