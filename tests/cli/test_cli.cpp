// The skyreg binary end to end: real fixture, folder mode, and one clear error line for bad input.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdio>
#include <filesystem>
#include <random>
#include <fstream>

#include "skyreg/core/fs.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "cli/cli_util.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {
using Result = test::CliResult;
using test::expect_one_error_line;

const std::string kData = SKYREG_TEST_DATA;
const std::string kReal = kData + "/skyreg_real/chicago_frame_000496.npz";

fs::path scratch() {
  return test::scratch_dir("skyreg_test_cli");
}

Result run(const std::string& args) {
  return test::run_shell(std::string(SKYREG_BINARY) + " " + args, (scratch() / "stderr.txt").string());
}
}  // namespace

TEST(Cli, GpsOfTheRealFrameEvaluatesToZero) {
  const std::string out = (scratch() / "gps.npz").string();
  Result r = run("gps --frame " + kReal + " --out " + out);
  ASSERT_EQ(r.code, 0) << r.err;
  const io::LatLonMap m = io::read_prediction_npz(out);
  EXPECT_EQ(m.rows(), 1080);
  const std::string json = (scratch() / "self.json").string();
  r = run("eval -q --gt " + kReal + " --pred " + out + " --json " + json);
  ASSERT_EQ(r.code, 0) << r.err;
  const auto j = io::read_json(json);
  EXPECT_EQ(j["dense"]["mean_ge_m"].get<double>(), 0.0);
  EXPECT_EQ(j["median_gps"]["mean_ge_m"].get<double>(), 0.0);
  EXPECT_EQ(j["per_image"][0]["num_valid"].get<int>(), 1080 * 1920);
  EXPECT_NE(r.out.find("pixel-wise"), std::string::npos);
  // An explicit WGS84 request on a sphere-based eval NPZ is refused, not silently mixed.
  r = run("gps --frame " + kReal + " --out " + out + " --earth wgs84");
  expect_one_error_line(r, "silently mix");
}

// A frame made on WGS84 says so: gps takes its model, refuses another, and eval asks for it.
TEST(Cli, AFrameOnWgs84IsReadOnWgs84) {
  const fs::path d = scratch() / "s84";
  ASSERT_EQ(run("synth -q --preset suburban --scenes 1 --views 1 --size 96x64 --earth wgs84 --out " + d.string()).code, 0);
  const std::string frame = (d / "scene_000/GT_NPZ/drone_000.npz").string(), out = (scratch() / "g84.npz").string();
  Result r = run("gps --frame " + frame + " --out " + out);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("earth model wgs84 (as the frame states)"), std::string::npos) << r.out;
  expect_one_error_line(run("gps --frame " + frame + " --earth sphere --out " + out), "tens of km off");
  expect_one_error_line(run("eval --gt " + frame + " --pred " + out), "give --earth wgs84");
  r = run("eval -q --earth wgs84 --gt " + frame + " --pred " + out + " --json " + (scratch() / "e84.json").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(io::read_json((scratch() / "e84.json").string())["dense"]["mean_ge_m"].get<double>(), 0.0);
}

TEST(Cli, InfoFlagsWgs84AsInconsistentForTheRealFrame) {
  const Result r = run("info " + kReal);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("eval NPZ"), std::string::npos);
  EXPECT_NE(r.out.find("camera centre (sphere): lat 41.85"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("sphere   median"), std::string::npos);
  EXPECT_NE(r.out.find("consistent"), std::string::npos);
  EXPECT_NE(r.out.find("INCONSISTENT"), std::string::npos);
  EXPECT_NE(r.out.find("use --earth sphere"), std::string::npos);
}

TEST(Cli, InfoUnderstandsOtherFormats) {
  EXPECT_NE(run("info " + kData + "/focal/focal_weiszfeld.safetensors").out.find("safetensors"), std::string::npos);
  EXPECT_NE(run("info " + kData + "/numpy/f8_c.npy").out.find("float64 (3, 4)"), std::string::npos);
  EXPECT_NE(run("info " + kData + "/eval_cases/pred/pittsburgh/d_resize_small.npz").out.find("prediction"),
            std::string::npos);
  EXPECT_NE(run("info " + kData + "/eval_cases/gt/landmark/h_frame.npz").out.find("frame NPZ"), std::string::npos);
}

TEST(Cli, InfoReadsGeoTiffFootprints) {
  io::GeoRaster r;
  r.width = 40;
  r.height = 30;
  r.geotransform = {445000.0, 10.0, 0.0, 4634000.0, 0.0, -10.0};
  r.has_geotransform = true;
  r.crs_wkt = "EPSG:32616";
  r.bands.push_back(cv::Mat(30, 40, CV_8U, cv::Scalar(7)));
  const std::string p = (scratch() / "tile.tif").string();
  io::write_geotiff(p, r);
  const Result res = run("info " + p);
  ASSERT_EQ(res.code, 0) << res.err;
  EXPECT_NE(res.out.find("UTM zone 16N"), std::string::npos) << res.out;
  // Top-left corner (445000, 4634000) in UTM 16N: cs2cs gives 41.853... N, -87.662... W.
  EXPECT_NE(res.out.find("top-left     lat 41.85"), std::string::npos) << res.out;
  r.crs_wkt.clear();
  r.has_geotransform = false;
  io::write_geotiff(p, r);
  EXPECT_NE(run("info " + p).out.find("georeferencing: none"), std::string::npos);
  std::ofstream(p, std::ios::binary) << "not a tiff";
  expect_one_error_line(run("info " + p), "tile.tif: not a readable raster");
}

TEST(Cli, BadInputGivesOneClearErrorLine) {
  const fs::path d = scratch();
  const std::string missing = (d / "missing.npz").string();
  expect_one_error_line(run("info " + missing), "missing.npz: no such file");
  expect_one_error_line(run("eval --gt " + missing + " --pred " + kReal), "missing.npz");
  // Truncated NPZ.
  {
    std::ifstream in(kReal, std::ios::binary);
    std::string bytes(std::istreambuf_iterator<char>(in), {});
    std::ofstream((d / "truncated.npz").string(), std::ios::binary) << bytes.substr(0, bytes.size() / 3);
  }
  expect_one_error_line(run("info " + (d / "truncated.npz").string()), "truncated.npz: not a valid .npz");
  expect_one_error_line(run("gps --frame " + (d / "truncated.npz").string() + " --out " + (d / "x.npz").string()),
                        "truncated.npz");
  // Missing keys, shape mismatch.
  const std::string pred = kData + "/eval_cases/pred/chicago/a_noise.npz";
  expect_one_error_line(run("gps --frame " + pred + " --out " + (d / "x.npz").string()), "not a SkyReg frame");
  // A lat/lon-only prediction is no ground truth (lat_deg/lon_deg maps are, as for the reference).
  const std::string latlon_pred = kData + "/eval_cases/pred/b_holes.npz";
  expect_one_error_line(run("eval --gt " + latlon_pred + " --pred " + pred), "not a SkyReg ground-truth file");
  {
    io::NpzWriter w((d / "shape.npz").string());
    w.add("lat_deg", io::NdArray(io::DType::F64, {4, 5}));
    w.add("lon_deg", io::NdArray(io::DType::F64, {5, 4}));
    w.close();
  }
  expect_one_error_line(run("eval --gt " + kData + "/eval_cases/gt/chicago/a_noise.npz --pred " +
                            (d / "shape.npz").string()),
                        "shapes differ");
  // Non-finite camera in a frame NPZ.
  {
    io::FrameNpz f;
    f.depth = Raster<double>(4, 4, 50.0);
    f.fov_vertical_deg = 40;
    f.pos_ecef = {6.4e6, 0, std::nan("")};
    io::write_frame_npz((d / "nan_cam.npz").string(), f);
  }
  expect_one_error_line(run("gps --frame " + (d / "nan_cam.npz").string() + " --out " + (d / "x.npz").string()),
                        "nan_cam.npz: pos_ecef contains NaN");
  // Empty overlap in single-file mode.
  expect_one_error_line(run("eval -q --gt " + kData + "/eval_cases/gt/chicago/i_no_overlap.npz --pred " + kData +
                            "/eval_cases/pred/chicago/i_no_overlap.npz"),
                        "empty overlap");
  expect_one_error_line(run("eval --gt " + kData + "/eval_cases/gt --pred " + pred), "must be a folder");
  expect_one_error_line(run("eval --gt " + kData + "/eval_cases/gt --pred " + kData + "/eval_cases/pred --shard 3/3"),
                        "--shard");
  EXPECT_FALSE(fs::exists(d / "x.npz"));  // nothing half-written was left behind
}

TEST(Cli, FolderModeCountsBadFilesAndGoesOn) {
  const fs::path d = scratch() / "folder";
  fs::remove_all(d);
  fs::copy(kData + "/eval_cases", d, fs::copy_options::recursive);
  std::ofstream(d / "pred" / "chicago" / "k_far.npz") << "corrupt";  // one unreadable prediction
  const std::string json = (d / "r.json").string(), csv = (d / "r.csv").string();
  const Result r = run("eval --gt " + (d / "gt").string() + " --pred " + (d / "pred").string() + " --json " + json +
                       " --csv " + csv);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("failed: chicago/k_far.npz"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("missing prediction: chicago/j_missing.npz"), std::string::npos);
  const auto j = io::read_json(json);
  EXPECT_EQ(j["dense"]["failed"].get<int>(), 2);
  EXPECT_EQ(j["dense"]["missing"].get<int>(), 1);
  EXPECT_EQ(j["dense"]["evaluated"].get<int>(), 8);
  EXPECT_EQ(j["per_image"].size(), 11u);
  EXPECT_TRUE(fs::exists(csv));
}

TEST(Cli, ShardsThenEvalMergeEqualTheFullRun) {
  const fs::path d = scratch();
  const std::string gt = kData + "/eval_cases/gt", pred = kData + "/eval_cases/pred";
  ASSERT_EQ(run("eval -q --gt " + gt + " --pred " + pred + " --json " + (d / "full.json").string()).code, 0);
  for (int i = 0; i < 2; ++i)
    ASSERT_EQ(run("eval -q --gt " + gt + " --pred " + pred + " --shard " + std::to_string(i) + "/2 --json " +
                  (d / ("s" + std::to_string(i) + ".json")).string())
                  .code,
              0);
  const Result m = run("eval-merge " + (d / "s1.json").string() + " " + (d / "s0.json").string() + " --json " +
                       (d / "merged.json").string());
  ASSERT_EQ(m.code, 0) << m.err;
  auto a = io::read_json((d / "full.json").string()), b = io::read_json((d / "merged.json").string());
  EXPECT_EQ(a["dense"].dump(), b["dense"].dump());
  EXPECT_EQ(a["median_gps"].dump(), b["median_gps"].dump());
  EXPECT_EQ(a["per_image"].dump(), b["per_image"].dump());
  expect_one_error_line(run("eval-merge " + (d / "s0.json").string() + " " + (d / "s0.json").string()),
                        "shard 0/2 is given twice");
}

TEST(Cli, SymlinkedFilesAreMatchedByTheirOwnNames) {
  // Datasets on clusters are often folders of symlinks; matching must not resolve them.
  const fs::path d = scratch() / "links";
  fs::remove_all(d);
  for (const char* side : {"gt", "pred"}) {
    fs::create_directories(d / side);
    fs::create_symlink(fs::absolute(kData + "/eval_cases/" + side + "/chicago/a_noise.npz"), d / side / "x.npz");
  }
  const std::string json = (d / "r.json").string();
  ASSERT_EQ(run("eval -q --gt " + (d / "gt").string() + " --pred " + (d / "pred").string() + " --json " + json).code, 0);
  const auto j = io::read_json(json);
  EXPECT_EQ(j["per_image"][0]["name"].get<std::string>(), "x.npz");
  EXPECT_GT(j["dense"]["mean_ge_m"].get<double>(), 1.0);  // the prediction, not the GT against itself
}

TEST(Cli, MalformedShardJsonIsAClearErrorNamingTheFile) {
  const fs::path d = scratch();
  std::ofstream(d / "bad_shard.json")
      << R"({"tool":"skyreg eval","radius_m":6371008.8,"total":1,"per_image":[{"index":0,"name":"a","status":"ok",)"
      << R"("dense_median_m":1.0,"gt_shape":[]}]})";
  expect_one_error_line(run("eval-merge " + (d / "bad_shard.json").string()), "bad_shard.json");
}

TEST(Cli, SynthWritesFilesEveryToolUnderstandsAndTheSameBytesTwice) {
  const fs::path d = scratch() / "synth";
  fs::remove_all(d);
  const std::string common = "synth -q --preset demo --views 2 --size 96x72 --tile-px 100 --seed 7 --out ";
  Result r = run(common + (d / "a").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("rays/s"), std::string::npos);
  ASSERT_EQ(run(common + (d / "b").string()).code, 0);
  size_t files = 0;
  for (const auto& e : fs::recursive_directory_iterator(d / "a")) {
    if (!e.is_regular_file()) continue;
    ++files;
    const fs::path twin = d / "b" / fs::relative(e.path(), d / "a");
    std::ifstream x(e.path(), std::ios::binary), y(twin, std::ios::binary);
    const std::string bx(std::istreambuf_iterator<char>(x), {}), by(std::istreambuf_iterator<char>(y), {});
    EXPECT_TRUE(bx == by) << e.path() << " differs between two runs with the same seed";
    if (e.path().extension() != ".json") {
      const Result info = run("info " + e.path().string());
      EXPECT_EQ(info.code, 0) << e.path() << ": " << info.err;
    }
  }
  EXPECT_EQ(files, 10u);  // manifest, preview, 4 reference files, 2 x (png + npz)
  r = run("eval -q --gt " + (d / "a/scene_000/queries").string() + " --pred " + (d / "a/scene_000/queries").string() +
          " --json " + (d / "self.json").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(io::read_json((d / "self.json").string())["dense"]["mean_ge_m"].get<double>(), 0.0);
}

TEST(Cli, SynthBadInputIsAClearError) {
  const fs::path d = scratch();
  expect_one_error_line(run("synth --preset moon --out " + (d / "x").string()), "unknown preset 'moon'");
  expect_one_error_line(run("synth --preset demo --size 0x0 --out " + (d / "x").string()), "--size");
  expect_one_error_line(run("synth --preset demo --size big --out " + (d / "x").string()), "--size");
  expect_one_error_line(run("synth --preset suburban --sat-size big --out " + (d / "x").string()), "--sat-size");
  expect_one_error_line(run("synth --preset suburban --sat-size 8x8 --out " + (d / "x").string()), "--sat-size");
  expect_one_error_line(run("synth --preset suburban --sat-size 0x0 --out " + (d / "x").string()), "--sat-size");
  expect_one_error_line(run("synth --preset urban --sat-size 1024x768 --out " + (d / "x").string()),
                        "--sat-size is for the suburban preset");
  expect_one_error_line(run("synth --preset urban --sat-sensor film --out " + (d / "x").string()),
                        "unknown satellite sensor 'film' (use ideal or web)");
  EXPECT_FALSE(fs::exists(d / "x"));  // refused before anything is written
  std::ofstream(d / "a_file") << "x";
  expect_one_error_line(run("synth --preset demo --out " + (d / "a_file" / "sub").string()), "cannot create folder");
}

TEST(Cli, IntrinsicsPrintsTheFocalOfAPointMap) {
  const std::string f = kData + "/focal/focal_weiszfeld.safetensors";
  Result r = run("intrinsics --pointmap " + f + " --key case3.pts3d --mode weiszfeld");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("focal 899.91"), std::string::npos) << r.out;
  r = run("intrinsics --pointmap " + f + " --key case2.pts3d");
  EXPECT_NE(r.out.find("focal 41"), std::string::npos) << r.out;  // 419.1 for a true 420; the reference says 22.2
  expect_one_error_line(run("intrinsics --pointmap " + f + " --key nope"), "no array 'nope'");
  expect_one_error_line(run("intrinsics --pointmap " + f + " --key case2.pts3d --mode best"), "--mode");
  // Every point behind the camera (a map mirrored through it projects to the same pixels, so every
  // estimator found a focal for it): refused.
  io::NdArray behind(io::DType::F32, {24, 32, 3});
  for (int i = 0; i < 24 * 32; ++i) {
    behind.data<float>()[3 * i] = float(-(i % 32 - 16) * 0.1);
    behind.data<float>()[3 * i + 1] = float(-(i / 32 - 12) * 0.1);
    behind.data<float>()[3 * i + 2] = -8;
  }
  const std::string b = (scratch() / "behind.npz").string();
  {
    io::NpzWriter w(b);
    w.add("pts3d", behind);
    w.close();
  }
  for (const char* mode : {"weiszfeld", "median", "robust"}) {
    const Result e = run("intrinsics --pointmap " + b + " --mode " + mode);
    EXPECT_EQ(e.code, 1) << mode << ": " << e.out;
  }
  expect_one_error_line(run("intrinsics --pointmap " + b + " --mode weiszfeld"), "768 of its 768 points are behind the camera");
  for (int i = 0; i < 24 * 32 * 3; ++i) behind.data<float>()[i] = std::nanf("");  // no point at all: "focal -nan" was printed
  {
    io::NpzWriter w(b);
    w.add("pts3d", behind);
    w.close();
  }
  expect_one_error_line(run("intrinsics --pointmap " + b + " --mode weiszfeld"), "no focal length fits the point map");
}

// The robust mode weighs by the confidences stored beside the point map (view1.pts3d -> view1.conf),
// or by the array --conf names; --conf none turns that off. The reference estimator never does.
TEST(Cli, IntrinsicsUsesTheConfidencesBesideThePointMap) {
  const int W = 32, H = 24;
  io::NdArray pts(io::DType::F32, {1, H, W, 3}), conf(io::DType::F32, {1, H, W}), wrong(io::DType::F32, {H, W + 1});
  for (int i = 0; i < W * H; ++i) {
    const double z = 10 + (i % 7), u = i % W - W / 2.0, v = i / W - H / 2.0;
    const bool junk = i % 5 < 3;  // 60% of the pixels: points far off their ray, at confidence 1
    pts.data<float>()[3 * i] = float(junk ? 3 * u * z / 80 + 2 : u * z / 80);
    pts.data<float>()[3 * i + 1] = float(v * z / 80);
    pts.data<float>()[3 * i + 2] = float(z);
    conf.data<float>()[i] = junk ? 1.0f : 9.0f;
  }
  const std::string f = (scratch() / "conf_map.npz").string();
  {
    io::NpzWriter w(f);
    w.add("view1.pts3d", pts);
    w.add("view1.conf", conf);
    w.add("other", wrong);
    w.close();
  }
  Result r = run("intrinsics --pointmap " + f);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("focal 80.0"), std::string::npos) << r.out;  // the true focal is 80
  EXPECT_NE(r.out.find("weighted by 'view1.conf'"), std::string::npos) << r.out;
  r = run("intrinsics --pointmap " + f + " --conf none");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out.find("weighted"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("focal 80.0"), std::string::npos) << r.out;
  EXPECT_EQ(run("intrinsics --pointmap " + f + " --mode weiszfeld").out.find("weighted"), std::string::npos);
  expect_one_error_line(run("intrinsics --pointmap " + f + " --conf nope"), "no array 'nope'");
  expect_one_error_line(run("intrinsics --pointmap " + f + " --mode weiszfeld --conf view1.conf"), "--conf is for --mode robust");
  expect_one_error_line(run("intrinsics --pointmap " + f + " --conf other"), "not an (H, W) confidence map");
}

namespace {
// A small synthetic benchmark shared by the registration tests.
fs::path synth_data() {
  const fs::path d = scratch() / "regdata";
  if (!fs::exists(d / "manifest.json")) {
    const Result r = run("synth -q --preset demo --views 2 --size 128x96 --tile-px 200 --seed 9 --out " + d.string());
    EXPECT_EQ(r.code, 0) << r.err;
  }
  return d;
}
}  // namespace

TEST(Cli, RegisterWritesEveryOutputAndTheOracleIsExact) {
  const fs::path d = synth_data(), out = scratch() / "reg_oracle";
  const std::string q = (d / "scene_000/queries/query_000").string(), ref = (d / "scene_000/reference").string();
  Result r = run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                 "/dsm.tif --method pointmap-anchored --backbone oracle --query-npz " + q + ".npz --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* f : {"latlon.npz", "latlon.tif", "summary.json", "overlay.png", "mosaic.tif", "footprint.geojson"})
    EXPECT_TRUE(fs::exists(out / f)) << f;
  const auto s = io::read_json((out / "summary.json").string());
  EXPECT_TRUE(s["ok"].get<bool>());
  EXPECT_TRUE(s["timings"].contains("recon_transfer_s"));
  EXPECT_TRUE(s["timings"].contains("outputs_s"));
  // The query camera the registration implies: the true one, from exact point maps.
  const auto truth = io::read_json((d / "manifest.json").string())["scenes"][0]["queries"][0]["camera"];
  ASSERT_TRUE(s.contains("focal_px") && s.contains("cam2world_colmajor")) << s.dump();
  EXPECT_NEAR(s["focal_px"].get<double>() / truth["K_colmajor"][0].get<double>(), 1.0, 0.01);
  double centre_error2 = 0;
  for (int k = 12; k < 15; ++k)
    centre_error2 += std::pow(s["cam2world_colmajor"][k].get<double>() - truth["cam2world_colmajor"][k].get<double>(), 2);
  EXPECT_LT(std::sqrt(centre_error2), 2.0) << s["camera_fit"].dump();
  EXPECT_GT(s["camera_fit"]["inliers"].get<int>(), s["camera_fit"]["points"].get<int>() * 9 / 10);
  // The query NPZ has the true camera, so the oracle gives X^{q,q} too: the paper's query focal and
  // relative pose, exact. The tile's frame is 1000 m above its centre, z down; the drone flies ~100 m up.
  EXPECT_NEAR(s["pointmap_query_focal_px"].get<double>() / truth["K_colmajor"][0].get<double>(), 1.0, 1e-5);
  EXPECT_NEAR(s["relative_pose"]["scale"].get<double>(), 1.0, 1e-5);
  EXPECT_GT(s["relative_pose"]["t"][2].get<double>(), 850.0);
  EXPECT_LT(s["relative_pose"]["t"][2].get<double>(), 950.0);
  r = run("eval -q --gt " + q + ".npz --pred " + (out / "latlon.npz").string() + " --json " + (out / "e.json").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const auto npz_eval = io::read_json((out / "e.json").string());
  EXPECT_LT(npz_eval["dense"]["mean_ge_m"].get<double>(), 0.5);
  // latlon.tif is the same prediction: eval reads it by its band names and gives the same numbers.
  r = run("eval -q --gt " + q + ".npz --pred " + (out / "latlon.tif").string() + " --json " + (out / "t.json").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const auto tif_eval = io::read_json((out / "t.json").string());
  EXPECT_EQ(tif_eval["dense"], npz_eval["dense"]);
  EXPECT_EQ(tif_eval["median_gps"], npz_eval["median_gps"]);
  EXPECT_EQ(io::read_metadata_item((out / "latlon.tif").string(), "SKYREG_LATLON_EARTH"), "");  // a tile's grid lat/lon
  const auto geo = io::read_json((out / "footprint.geojson").string());
  EXPECT_EQ(geo["features"][0]["geometry"]["type"], "Polygon");
  EXPECT_NE(run("info " + (out / "mosaic.tif").string()).out.find("WGS 84"), std::string::npos);
}

// A perspective reference has no affine grid, so the mosaic goes on a north-up lat/lon grid: a
// GeoTIFF that opens in place in QGIS. Each query pixel lands where its lat/lon says.
TEST(Cli, APerspectiveReferencesMosaicIsAGeoTiffOnALatLonGrid) {
  const fs::path d = scratch() / "subdata", out = scratch() / "reg_perspective";
  Result r = run("synth -q --preset suburban --views 1 --size 128x96 --tile-px 200 --seed 3 --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const fs::path s = d / "scene_000";
  r = run("register --query " + (s / "GT_Images/drone_000.png").string() + " --reference " +
          (s / "GT_Sat_Images/sat_000.png").string() + " --ref-npz " + (s / "GT_Sat_NPZ/sat_000.npz").string() +
          " --method pointmap-anchored --backbone oracle --query-npz " + (s / "GT_NPZ/drone_000.npz").string() +
          " --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  // A frame NPZ has its camera too: the oracle's X^{q,q} gives the relative pose, exact.
  const auto summary = io::read_json((out / "summary.json").string());
  ASSERT_TRUE(summary.contains("relative_pose")) << summary.dump();
  EXPECT_NEAR(summary["relative_pose"]["scale"].get<double>(), 1.0, 1e-5);
  // Its lat/lon came from ECEF on the sphere: latlon.tif says so as latlon.npz does (a tile's do not).
  EXPECT_EQ(io::read_metadata_item((out / "latlon.tif").string(), "SKYREG_LATLON_EARTH"), "sphere");
  const io::GeoRaster m = io::read_georeferenced((out / "mosaic.tif").string());
  EXPECT_NE(run("info " + (out / "mosaic.tif").string()).out.find("WGS 84"), std::string::npos);
  ASSERT_EQ(m.bands.size(), 4u);
  const io::LatLonMap truth = io::read_ground_truth_npz((s / "GT_NPZ/drone_000.npz").string(), geo::EarthModel::sphere());
  const cv::Mat query = io::read_image_bgr((s / "GT_Images/drone_000.png").string());
  int checked = 0, right = 0, covered = 0;
  for (int v = 8; v < query.rows - 8; v += 11)
    for (int u = 8; u < query.cols - 8; u += 13) {
      if (!truth.valid(v, u)) continue;
      const cv::Point2d p = m.crs_to_pixel_center(truth.lon(v, u), truth.lat(v, u));
      const int x = int(std::lround(p.x)), y = int(std::lround(p.y));
      ASSERT_TRUE(x >= 0 && y >= 0 && x < m.width && y < m.height) << u << "," << v;
      ++checked;
      // Covered there, by the query's colours within 2 px of the pixel: each channel within their range
      // (the mosaic samples the photo bilinearly, and a cell spans about a query pixel).
      if (!m.bands[3].at<uint8_t>(y, x)) continue;
      ++covered;
      const cv::Vec3b c(m.bands[2].at<uint8_t>(y, x), m.bands[1].at<uint8_t>(y, x), m.bands[0].at<uint8_t>(y, x));
      cv::Vec3b lo(255, 255, 255), hi(0, 0, 0);
      for (int dv = -2; dv <= 2; ++dv)
        for (int du = -2; du <= 2; ++du)
          for (int k = 0; k < 3; ++k) {
            lo[k] = std::min(lo[k], query.at<cv::Vec3b>(v + dv, u + du)[k]);
            hi[k] = std::max(hi[k], query.at<cv::Vec3b>(v + dv, u + du)[k]);
          }
      bool within = true;
      for (int k = 0; k < 3; ++k) within = within && c[k] + 1 >= lo[k] && c[k] <= hi[k] + 1;
      right += within;
    }
  ASSERT_GT(checked, 40);
  EXPECT_GT(covered, checked * 95 / 100) << covered << " of " << checked;  // no holes between the pixels
  EXPECT_GT(right, checked * 9 / 10) << right << " of " << checked;
}

// Transparent pixels (an alpha band of 0: undistorted photos' borders, a render's empty sky) show
// nothing: a query's are left out of its lat/lon and mosaic, a perspective reference's out of its
// valid pixels, and both are said.
TEST(Cli, TransparentPixelsOfAQueryOrAPerspectiveReferenceAreLeftOut) {
  const fs::path d = scratch() / "alpha_data";
  Result r = run("synth -q --preset suburban --views 1 --size 128x96 --tile-px 200 --seed 3 --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const fs::path s = d / "scene_000";
  const std::string photo = (s / "GT_Images/drone_000.png").string(), sat = (s / "GT_Sat_Images/sat_000.png").string();
  const auto with_alpha = [](const std::string& from, const std::string& to, const cv::Rect& shown) {
    const cv::Mat bgr = io::read_image_bgr(from);
    cv::Mat alpha = cv::Mat::zeros(bgr.size(), CV_8U), bgra;
    alpha(shown).setTo(255);
    cv::merge(std::vector<cv::Mat>{bgr, alpha}, bgra);
    io::write_image(to, bgra);
  };
  const std::string bordered = (scratch() / "bordered.png").string(), half = (scratch() / "half_sat.png").string();
  with_alpha(photo, bordered, cv::Rect(10, 10, 108, 76));  // a 10-px transparent border
  with_alpha(sat, half, cv::Rect(0, 0, 64, 96));            // the reference's right half transparent
  cv::Mat opaque;
  (void)io::read_image_bgr(bordered, &opaque);
  EXPECT_EQ(cv::countNonZero(opaque), 108 * 76);
  (void)io::read_image_bgr(photo, &opaque);
  EXPECT_TRUE(opaque.empty());  // no alpha band: nothing to leave out
  const auto reg = [&](const std::string& query, const std::string& reference, const std::string& name) {
    const fs::path out = scratch() / name;
    const Result res = run("register --query " + query + " --reference " + reference + " --ref-npz " +
                           (s / "GT_Sat_NPZ/sat_000.npz").string() + " --method pointmap-anchored --backbone oracle "
                           "--query-npz " + (s / "GT_NPZ/drone_000.npz").string() + " --out " + out.string());
    EXPECT_EQ(res.code, 0) << res.err;
    return std::pair{res, out};
  };
  const auto [plain, plain_out] = reg(photo, sat, "alpha_plain");
  const auto [border, border_out] = reg(bordered, sat, "alpha_border");
  const auto [halved, halved_out] = reg(photo, half, "alpha_half");
  const nlohmann::json a = io::read_json((plain_out / "summary.json").string());
  const nlohmann::json b = io::read_json((border_out / "summary.json").string());
  const nlohmann::json c = io::read_json((halved_out / "summary.json").string());
  EXPECT_FALSE(a.contains("query_transparent_pixels"));
  ASSERT_TRUE(b.contains("query_transparent_pixels")) << b.dump();
  const size_t left_out = b["query_transparent_pixels"].get<size_t>();
  EXPECT_GT(left_out, 0u);
  EXPECT_EQ(b["valid_pixels"].get<size_t>() + left_out, a["valid_pixels"].get<size_t>());
  // The camera explaining the lat/lon is fitted to the pixels left.
  ASSERT_TRUE(a.contains("camera_fit") && b.contains("camera_fit")) << b.dump();
  EXPECT_NE(b["camera_fit"], a["camera_fit"]);  // (the border's pixels had been in it)
  EXPECT_NEAR(b["focal_px"].get<double>(), a["focal_px"].get<double>(), 0.01 * a["focal_px"].get<double>());
  EXPECT_NE(border.err.find("query: " + std::to_string(left_out) + " pixels are transparent"), std::string::npos) << border.err;
  const io::LatLonMap m = io::read_prediction((border_out / "latlon.npz").string());
  for (int v = 0; v < m.rows(); ++v)
    for (int u = 0; u < m.cols(); ++u) {
      if (u < 10 || v < 10 || u >= 118 || v >= 86) {
        ASSERT_FALSE(m.valid(v, u)) << u << "," << v;
      }
    }
  // The reference's right half has a depth everywhere: all of it is left out (its matches with it).
  EXPECT_NE(halved.err.find("reference: " + std::to_string(64 * 96) + " pixels of " + half +
                            " are transparent (alpha 0) where its depth has values"),
            std::string::npos) << halved.err;
  EXPECT_TRUE(c["ok"].get<bool>());
}

TEST(Cli, RegisterFromPointMapsComputedElsewhere) {
  const fs::path d = synth_data(), out = scratch() / "reg_file";
  const std::string q = (d / "scene_000/queries/query_000").string(), ref = (d / "scene_000/reference").string();
  // MASt3R-style names, as the official Python code writes them for the pair (reference, query):
  // here simply a flat plane for the reference and the query, so the result is wrong but well-formed.
  io::NpzWriter w((out.string() + ".npz"));
  io::NdArray r3(io::DType::F32, {1, 200, 200, 3}), q3(io::DType::F32, {1, 96, 128, 3});
  float* rp = r3.data<float>();
  for (int i = 0; i < 200 * 200; ++i) { rp[3 * i] = float(i % 200); rp[3 * i + 1] = float(i / 200); rp[3 * i + 2] = 10; }
  float* qp = q3.data<float>();
  for (int i = 0; i < 96 * 128; ++i) { qp[3 * i] = float(50 + (i % 128) * 0.5); qp[3 * i + 1] = float(60 + (i / 128) * 0.5); qp[3 * i + 2] = 10; }
  // X^{q,q} too, with X^{q,r} = 2 X^{q,q} + (1, 2, 3): the relative pose must come out as that.
  io::NdArray self(io::DType::F32, {96, 128, 3});
  for (int i = 0; i < 96 * 128 * 3; ++i) self.data<float>()[i] = (qp[i] - float(1 + i % 3)) / 2;
  w.add("view1.pts3d", r3);
  w.add("view2.pts3d_in_other_view", q3);
  w.add("query_self_pts3d", self);
  w.close();
  const Result r = run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                       "/dsm.tif --method pointmap-anchored --pointmaps " + out.string() + ".npz --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const auto summary = io::read_json((out / "summary.json").string());
  EXPECT_NE(summary["backbone"].get<std::string>().find("file:"), std::string::npos);
  ASSERT_TRUE(summary.contains("relative_pose")) << summary.dump();
  EXPECT_NEAR(summary["relative_pose"]["scale"].get<double>(), 2.0, 1e-4);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(summary["relative_pose"]["t"][k].get<double>(), k + 1.0, 1e-3);
  EXPECT_TRUE(summary.contains("pointmap_query_focal_px"));
  // An unusable X^{q,q} is reported; the registration, which does not need it, stands.
  {
    io::NpzWriter nan_self((out.string() + "_nan.npz"));
    io::NdArray nan3(io::DType::F32, {96, 128, 3});
    for (int i = 0; i < 96 * 128 * 3; ++i) nan3.data<float>()[i] = std::nanf("");
    nan_self.add("view1.pts3d", r3);
    nan_self.add("view2.pts3d_in_other_view", q3);
    nan_self.add("query_self_pts3d", nan3);
    nan_self.close();
  }
  ASSERT_EQ(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                "/dsm.tif --method pointmap-anchored --pointmaps " + out.string() + "_nan.npz --out " + out.string() + "_nan")
                .code,
            0);
  const auto nan_summary = io::read_json((out.string() + "_nan/summary.json"));
  EXPECT_TRUE(nan_summary["ok"].get<bool>());
  EXPECT_NE(nan_summary.value("relative_pose_failure", "").find("X^{q,q}"), std::string::npos) << nan_summary.dump();
  // The flat plane is no view of the city's roofs and streets: no camera explains what it registers,
  // and that is said (a network that does not fit the pair gives such maps).
  EXPECT_NE(r.err.find("the registered lat/lon are unverified"), std::string::npos) << r.err;
  // A point map of the wrong size is refused with the file named.
  const Result bad = run("register --query " + ref + "/tile.png --reference " + ref + "/tile.tif --dem " + ref +
                         "/dsm.tif --method pointmap --pointmaps " + out.string() + ".npz --out " + out.string() + "_bad");
  EXPECT_EQ(bad.code, 1);
  EXPECT_NE(bad.err.find("query point map is 128x96"), std::string::npos) << bad.err;
}

static std::string read_file(const fs::path& p) { return read_text_file(p.string()); }

// The output folder changes as a whole or not at all: a file that cannot be replaced stops the run
// before anything is replaced, a write cut short (SIGKILL) leaves a temporary that the next run
// clears, and an --out that cannot be a folder is said before the registration, with why.
TEST(Cli, RegisterReplacesTheOutputFolderAsAWhole) {
  const fs::path d = synth_data(), out = scratch() / "reg_whole";
  const std::string q = (d / "scene_000/queries/query_00").string(), ref = (d / "scene_000/reference").string();
  const std::string args = " --reference " + ref + "/tile.tif --dem " + ref + "/dsm.tif --method pointmap-anchored --out ";
  const auto query = [&](const char* k) { return q + k + ".png --query-npz " + q + k + ".npz"; };
  fs::remove_all(out);
  ASSERT_EQ(run("register --query " + query("0") + args + out.string()).code, 0);
  const std::string before = read_file(out / "latlon.npz"), summary_before = read_file(out / "summary.json");
  // overlay.png is now a folder: the second query's run must not replace the first's latlon.npz.
  fs::remove(out / "overlay.png");
  fs::create_directory(out / "overlay.png");
  // Left by killed runs (no such process, an hour ago): a file, and a staging folder with a file.
  const fs::path stale = out / ".tmp-99999999-latlon.tif", stale_stage = out / ".tmp-99999998-outputs";
  { std::ofstream(stale) << "cut short"; }
  fs::create_directories(stale_stage / "previous");
  { std::ofstream(stale_stage / "previous" / "latlon.npz") << "cut short"; }
  for (const fs::path& p : {stale, stale_stage / "previous" / "latlon.npz", stale_stage / "previous", stale_stage})
    fs::last_write_time(p, fs::file_time_type::clock::now() - std::chrono::hours(1));
  const fs::path fresh = out / ".tmp-99999997-mosaic.tif";  // another host's write going on now
  { std::ofstream(fresh) << "being written"; }
  expect_one_error_line(run("register --query " + query("1") + args + out.string()), "overlay.png: is in the way");
  EXPECT_EQ(read_file(out / "latlon.npz"), before);
  EXPECT_EQ(read_file(out / "summary.json"), summary_before);
  EXPECT_FALSE(fs::exists(stale));
  EXPECT_FALSE(fs::exists(stale_stage));
  EXPECT_TRUE(fs::exists(fresh));
  fs::remove(fresh);
  for (const auto& e : fs::directory_iterator(out))
    EXPECT_NE(e.path().filename().string().rfind(".tmp-", 0), 0u) << e.path();
  fs::remove(out / "overlay.png");
  ASSERT_EQ(run("register --query " + query("1") + args + out.string()).code, 0);
  EXPECT_NE(read_file(out / "latlon.npz"), before);
  // An --out below a file.
  const auto t0 = std::chrono::steady_clock::now();
  expect_one_error_line(run("register --query " + query("1") + args + (out / "summary.json" / "sub").string()),
                        "summary.json is a file, not a folder");
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 20.0);
}

TEST(Cli, RegisterBadInputIsAClearErrorOrACountedFailure) {
  const fs::path d = synth_data(), out = scratch() / "reg_bad";
  const std::string q = (d / "scene_000/queries/query_000").string(), ref = (d / "scene_000/reference").string();
  expect_one_error_line(run("register --query " + (out / "nope.png").string() + " --reference " + ref + "/tile.tif --dem " +
                            ref + "/dsm.tif --method center --out " + out.string()),
                        "nope.png: no such file");
  // A reference without georeferencing.
  expect_one_error_line(run("register --query " + q + ".png --reference " + q + ".png --dem " + ref +
                            "/dsm.tif --method center --out " + out.string()),
                        "has no georeferencing");
  // A tile and a surface model of different grids.
  expect_one_error_line(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + (out / "x").string() +
                            " --method center --out " + out.string()),
                        "no such file");
  // No matches: a blank query. The failure is reported and summary.json says why; the maps of an
  // earlier, successful run into the same folder are gone with it.
  ASSERT_EQ(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                "/dsm.tif --method center --out " + out.string())
                .code,
            0);
  ASSERT_TRUE(fs::exists(out / "latlon.npz"));
  io::write_image((out / "blank.png").string(), cv::Mat(96, 128, CV_8UC3, cv::Scalar(90, 90, 90)));
  expect_one_error_line(run("register --query " + (out / "blank.png").string() + " --reference " + ref + "/tile.tif --dem " +
                            ref + "/dsm.tif --method homography --out " + out.string()),
                        "registration failed");
  EXPECT_FALSE(io::read_json((out / "summary.json").string())["ok"].get<bool>());
  for (const char* f : {"latlon.npz", "latlon.tif", "overlay.png", "mosaic.tif", "footprint.geojson"})
    EXPECT_FALSE(fs::exists(out / f)) << f;
  expect_one_error_line(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                            "/dsm.tif --method magic --out " + out.string()),
                        "unknown method");
  expect_one_error_line(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                            "/dsm.tif --method homography --max-features -1 --out " + out.string()),
                        "--max-features must be between 0 (no cap) and 1000000");
  expect_one_error_line(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                            "/dsm.tif --method homography --ratio 1.5 --out " + out.string()),
                        "--ratio must be in (0, 1]");
  expect_one_error_line(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                            "/dsm.tif --method pnp-dem --budget-s -2 --out " + out.string()),
                        "--budget-s must be seconds, at least 0");
  expect_one_error_line(run("bench --data " + d.string() + " --methods pointmap --min-conf -1 --out " + out.string()),
                        "--min-conf must be at least 0");
  expect_one_error_line(run("bench --data " + d.string() + " --split all --methods mast3r-pnp --out " + out.string()),
                        "mast3r-pnp needs a backbone with descriptors");
  expect_one_error_line(run("register --query " + q + ".png --query-npz " + q + ".npz --reference " + ref +
                            "/tile.tif --dem " + ref + "/dsm.tif --method pointmap --earth wgs84 --out " + out.string()),
                        "would mix Earth models");
  expect_one_error_line(run("bench --data " + d.string() + " --split all --methods center --earth wgs84 --out " + out.string()),
                        "would mix Earth models");
  const Result unused = run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                            "/dsm.tif --method homography --focal 400 --out " + (out / "unused").string());
  EXPECT_NE(unused.err.find("note: --focal is for pnp-dem and mast3r-pnp; homography does not use it"), std::string::npos)
      << unused.err;
  expect_one_error_line(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                            "/dsm.tif --method homography --max-ref-side 3 --out " + out.string()),
                        "--max-ref-side must be 0 (native resolution) or at least 64 px");
  expect_one_error_line(run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                            "/dsm.tif --method homography --out ''"),
                        "no output folder given");
}

TEST(Cli, BenchPrintsBothTablesAndGoesOnAfterAFailingQuery) {
  const fs::path d = scratch() / "benchdata";
  fs::remove_all(d);
  fs::copy(synth_data(), d, fs::copy_options::recursive);
  const fs::path out = scratch() / "bench_out";
  fs::remove_all(out);
  // A first run where every query registers, then one where a query fails, into the same folder:
  // the failed query's prediction from the first run must not be evaluated as if it were new.
  ASSERT_EQ(run("bench -q --data " + d.string() + " --split all --methods pointmap-anchored --out " + out.string()).code, 0);
  EXPECT_EQ(io::read_json((out / "pointmap-anchored/eval.json").string())["dense"]["evaluated"].get<int>(), 2);
  std::ofstream(d / "scene_000/queries/query_001.png") << "broken";  // one unreadable query image
  const Result r = run("bench -q --data " + d.string() + " --split all --methods pointmap,pointmap-anchored,center --out " +
                       out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("pixel-wise geo-registration"), std::string::npos);
  EXPECT_NE(r.out.find("median-GPS geo-registration"), std::string::npos);
  EXPECT_NE(r.out.find("time per query"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("query_001"), std::string::npos) << r.err;
  const auto e = io::read_json((out / "pointmap-anchored/eval.json").string());
  EXPECT_EQ(e["dense"]["total"].get<int>(), 2);
  EXPECT_EQ(e["dense"]["missing"].get<int>(), 1);  // the failed registration counts as a miss
  EXPECT_LT(e["dense"]["mean_ge_m"].get<double>(), 0.5);
  EXPECT_TRUE(fs::exists(out / "error_cdf.png"));
  EXPECT_TRUE(fs::exists(out / "center/per_image.csv"));
  // When every query fails, the mean error over registered images is undefined: "-", as eval prints it.
  std::ofstream(d / "scene_000/queries/query_000.png") << "broken";
  const fs::path none = scratch() / "bench_none";
  fs::remove_all(none);
  const Result all_failed = run("bench -q --data " + d.string() + " --split all --methods pointmap-anchored --out " +
                                none.string());
  ASSERT_EQ(all_failed.code, 0) << all_failed.err;
  EXPECT_EQ(all_failed.out.find("nan"), std::string::npos) << all_failed.out;
  EXPECT_NE(all_failed.out.find("pointmap-anchored         2      2         -   0.00"), std::string::npos)
      << all_failed.out;
}

// Shards of a benchmark share --out: each keeps its own tables and evaluation (a .shard-i-of-n
// suffix), and eval-merge joins them into exactly the unsharded numbers.
TEST(Cli, BenchShardsKeepTheirOwnResultsAndMergeToTheWholeRun) {
  const fs::path d = synth_data(), whole = scratch() / "bench_whole", sharded = scratch() / "bench_sharded";
  fs::remove_all(whole);
  fs::remove_all(sharded);
  const std::string bench = "bench -q --data " + d.string() + " --split all --methods center,pointmap-anchored --out ";
  ASSERT_EQ(run(bench + whole.string()).code, 0);
  for (const char* shard : {"0/2", "1/2"}) {
    const Result r = run(bench + sharded.string() + " --shard " + shard);
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_NE(r.out.find("1 of 2 pairs"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("eval-merge"), std::string::npos) << r.out;
  }
  for (const char* m : {"center", "pointmap-anchored"}) {
    EXPECT_FALSE(fs::exists(sharded / m / "eval.json")) << m;
    const fs::path a = sharded / m / "eval.shard-0-of-2.json", b = sharded / m / "eval.shard-1-of-2.json";
    ASSERT_TRUE(fs::exists(a) && fs::exists(b)) << m;
    EXPECT_EQ(io::read_json(a.string())["dense"]["total"].get<int>(), 1);
    EXPECT_TRUE(fs::exists(sharded / m / "summaries.shard-1-of-2.json"));
    const fs::path merged = sharded / m / "merged.json";
    ASSERT_EQ(run("eval-merge " + a.string() + " " + b.string() + " --json " + merged.string()).code, 0);
    const auto w = io::read_json((whole / m / "eval.json").string()), g = io::read_json(merged.string());
    for (const char* protocol : {"dense", "median_gps"}) {
      EXPECT_EQ(g[protocol]["total"], w[protocol]["total"]) << m;
      EXPECT_DOUBLE_EQ(g[protocol]["mean_ge_m"].get<double>(), w[protocol]["mean_ge_m"].get<double>()) << m;
    }
  }
  EXPECT_TRUE(fs::exists(sharded / "tables.shard-0-of-2.txt"));
  EXPECT_NE(run(bench + sharded.string() + " --shard 5/9").code, 0);  // a shard beyond the pairs
}

TEST(Cli, HomographyAndPnpDemAreNearExactOnAFlatScene) {
  // With no relief a homography is exact and PnP on the flat surface recovers the camera.
  const fs::path d = scratch() / "flatdata", out = scratch() / "flat_bench";
  Result r = run("synth -q --preset flat --views 2 --seed 42 --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.err;
  // A time budget far above what the views need changes nothing and is recorded.
  r = run("bench -q --data " + d.string() + " --split all --methods homography,pnp-dem --budget-s 600 --out " +
          out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  for (const auto& q : io::read_json((out / "pnp-dem/summaries.json").string())) {
    EXPECT_DOUBLE_EQ(q["budget_s"].get<double>(), 600) << q.dump();
    EXPECT_FALSE(q["stopped_at_budget"].get<bool>()) << q.dump();
  }
  for (const char* m : {"homography", "pnp-dem"}) {
    const auto e = io::read_json((out / m / "eval.json").string());
    EXPECT_EQ(e["dense"]["evaluated"].get<int>(), 2) << m;
    EXPECT_LT(e["dense"]["mean_ge_m"].get<double>(), 1.5) << m;
  }
  // pnp-dem's per-stage timings name its parts: features and matching, then each search round run.
  const auto t = io::read_json((out / "pnp-dem/summaries.json").string())[0]["timings"];
  for (const char* stage : {"surface_mesh_s", "pnp_features_matching_s", "pnp_search_round1_s", "raycast_s"})
    EXPECT_TRUE(t.contains(stage)) << stage << " in " << t.dump();
  EXPECT_LE(t["pnp_features_matching_s"].get<double>() + t["pnp_search_round1_s"].get<double>(),
            t["matching_pnp_s"].get<double>());
  // synth's queries have their true cameras: pnp-dem's are checked against them, and the table says
  // how its registrations and failures fare (both registered, the found camera near the true one).
  for (const auto& q : io::read_json((out / "pnp-dem/summaries.json").string())) {
    ASSERT_TRUE(q.contains("pnp_true_camera")) << q.dump();
    EXPECT_TRUE(q["pnp_true_camera"]["passes_render_test"].get<bool>()) << q.dump();
    EXPECT_LT(q["pnp_true_camera"]["found_offset_m"].get<double>(), 2.0) << q.dump();
  }
  EXPECT_FALSE(io::read_json((out / "homography/summaries.json").string())[0].contains("pnp_true_camera"));
  // --heading truth: each query's heading prior from its true camera. pnp-dem keeps only cameras
  // within 30 degrees of it, so registering at the true camera shows the prior is the true heading.
  r = run("bench -q --data " + d.string() + " --split all --methods pnp-dem --heading truth:5 --out " +
          (scratch() / "flat_heading").string());
  ASSERT_EQ(r.code, 0) << r.err;
  for (const auto& q : io::read_json((scratch() / "flat_heading/pnp-dem/summaries.json").string())) {
    ASSERT_TRUE(q["ok"].get<bool>()) << q.dump();
    EXPECT_LT(q["pnp_true_camera"]["found_offset_m"].get<double>(), 2.0) << q.dump();
  }
  r = run("bench -q --data " + d.string() + " --split all --methods pnp-dem --heading north --out " +
          (scratch() / "flat_heading").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("--heading must be truth or truth:MAX_ERROR_DEG"), std::string::npos) << r.err;
  const std::string tables = read_text_file((out / "tables.txt").string());
  EXPECT_NE(tables.find("against the true query cameras"), std::string::npos) << tables;
  EXPECT_NE(tables.find("search missed"), std::string::npos) << tables;
}

// A query larger than --match-max-side is matched scaled down, and the result still covers every
// full-size pixel: on a flat scene both methods stay near-exact, and pnp-dem's focal is the
// full-size camera's. A wrong scale in the mapping back would show as metres here.
TEST(Cli, ALargeQueryIsMatchedScaledDownAndRegisteredAtFullSize) {
  const fs::path d = scratch() / "flatbig";
  Result r = run("synth -q --preset flat --views 1 --size 640x480 --seed 11 --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string q = (d / "scene_000/queries/query_000").string(), ref = (d / "scene_000/reference").string();
  const double true_focal =
      io::read_json((d / "manifest.json").string())["scenes"][0]["queries"][0]["camera"]["K_colmajor"][0].get<double>();
  for (const char* m : {"homography", "pnp-dem"}) {
    const fs::path out = scratch() / (std::string("big_") + m);
    r = run("register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref + "/dsm.tif --method " + m +
            " --match-max-side 320 --query-npz " + q + ".npz --out " + out.string());
    ASSERT_EQ(r.code, 0) << m << ": " << r.err;
    const auto s = io::read_json((out / "summary.json").string());
    EXPECT_EQ(s["matching_size"], nlohmann::json::array({320, 240})) << m;
    EXPECT_EQ(io::read_prediction_npz((out / "latlon.npz").string()).cols(), 640) << m;
    ASSERT_TRUE(s.contains("focal_px")) << m << s.dump();
    EXPECT_NEAR(s["focal_px"].get<double>() / true_focal, 1.0, 0.03) << m;
    if (std::string(m) == "pnp-dem") {  // the true camera, checked at the matching size
      ASSERT_TRUE(s.contains("pnp_true_camera")) << s.dump();
      EXPECT_TRUE(s["pnp_true_camera"]["passes_render_test"].get<bool>()) << s.dump();
      EXPECT_GE(s["pnp_true_camera"]["global_inliers"].get<int>(), 15) << s.dump();
      EXPECT_LT(s["pnp_true_camera"]["found_offset_m"].get<double>(), 2.0) << s.dump();
      EXPECT_GT(s["timings"]["true_camera_check_s"].get<double>(), 0.0) << s.dump();  // kept apart
      EXPECT_LE(s["timings"]["matching_pnp_s"].get<double>(), s["timings"]["total_s"].get<double>());
    }
    r = run("eval -q --gt " + q + ".npz --pred " + (out / "latlon.npz").string() + " --json " + (out / "e.json").string());
    ASSERT_EQ(r.code, 0) << r.err;
    // Measured 0.27 m (homography, 0.29 at full size) and 0.09 m (pnp-dem, 0.07 at full size).
    EXPECT_LT(io::read_json((out / "e.json").string())["dense"]["mean_ge_m"].get<double>(),
              std::string(m) == "pnp-dem" ? 0.2 : 0.5)
        << m;
  }
}

// At a terminal, register says which pnp-dem search round is running (a failing view takes ~20 s);
// in a pipe or a log, stderr stays as it was.
TEST(Cli, RegisterTellsATerminalWhichPnpDemRoundRuns) {
  if (std::system("command -v script >/dev/null 2>&1") != 0) GTEST_SKIP() << "needs script(1) for a terminal";
  const fs::path d = scratch() / "flatsmall";
  Result r = run("synth -q --preset flat --views 1 --size 320x240 --seed 12 --out " + d.string());
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string q = (d / "scene_000/queries/query_000").string(), ref = (d / "scene_000/reference").string();
  const std::string args = "register --query " + q + ".png --reference " + ref + "/tile.tif --dem " + ref +
                           "/dsm.tif --method pnp-dem --out " + (scratch() / "tty_reg").string();
  r = run(args);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.err.find("search round"), std::string::npos) << r.err;
  const std::string log = (scratch() / "tty.txt").string();
  ASSERT_EQ(std::system(("script -qec '" + std::string(SKYREG_BINARY) + " " + args + "' /dev/null > " + log + " 2>&1").c_str()), 0);
  std::ifstream f(log);
  const std::string out((std::istreambuf_iterator<char>(f)), {});
  EXPECT_NE(out.find("pnp-dem: search round 1"), std::string::npos) << out;
  EXPECT_NE(out.find("pixels registered"), std::string::npos) << out;
}

// A valid archive whose deflated member really holds 1.6 GB (1000:1, deflate's limit, so the ratio
// check passes): under a 1.5 GB address-space limit it is refused before the buffer is allocated.
TEST(Cli, HonestZipBombIsRefusedUnderAMemoryLimit) {
  if (std::system("/usr/bin/python3 -c 'import zipfile' 2>/dev/null") != 0) GTEST_SKIP() << "needs /usr/bin/python3";
  const fs::path d = scratch() / "bomb";
  fs::create_directories(d);
  const std::string bomb = (d / "bomb.npz").string(), err = (d / "err.txt").string();
  ASSERT_EQ(std::system(("/usr/bin/python3 " + std::string(SKYREG_SOURCE_DIR) + "/tests/cli/make_zip_bomb.py " + bomb).c_str()), 0);
  EXPECT_LT(fs::file_size(bomb), 2u << 20);
  const std::string cmd = "bash -c 'ulimit -v 1500000; exec " + std::string(SKYREG_BINARY) + " eval --gt " + kData +
                          "/eval_cases/gt/chicago/a_noise.npz --pred " + bomb + "' >/dev/null 2>" + err;
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 1);
  std::ifstream e(err);
  const std::string msg((std::istreambuf_iterator<char>(e)), {});
  EXPECT_NE(msg.find("array 'lat_deg' needs 1.60 GB, more than"), std::string::npos) << msg;
  EXPECT_EQ(msg.find("out of memory"), std::string::npos) << msg;
}

TEST(Cli, HostileSizesAreRefusedBeforeAllocatingUnderAMemoryLimit) {
  // Each file claims far more data than it holds; under `ulimit -v` (1.5 GB of address space) the
  // readers must answer with an error, not die allocating.
  const fs::path d = scratch() / "hostile";
  fs::create_directories(d);
  {  // an NPY header inside an NPZ claiming 1e6 x 1e6 float64 (8 TB) in a small member
    io::NpzWriter w((d / "huge_shape.npz").string(), false);
    std::string npy("\x93NUMPY\x01\x00", 8);
    std::string dict = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000, 1000000), }";
    dict.append(118 - dict.size(), ' ');
    dict += '\n';
    npy += char(dict.size() & 0xff);
    npy += char(dict.size() >> 8);
    npy += dict + std::string(64, '\0');
    w.add_raw_member_for_tests("lat_deg.npy", npy);
    w.add_raw_member_for_tests("lon_deg.npy", npy);
    w.close();
  }
  {  // safetensors whose tensor claims 4 GB at offsets past the end of the file
    std::string h = R"({"w":{"dtype":"F32","shape":[1073741824],"data_offsets":[0,4294967296]}})";
    std::string out(8, '\0');
    for (int i = 0; i < 8; ++i) out[size_t(i)] = char((h.size() >> (8 * i)) & 0xff);
    std::ofstream((d / "huge.safetensors").string(), std::ios::binary) << out << h << std::string(16, '\0');
  }
  {  // a LAS 1.2 header claiming 4e9 points (80 GB of records) in a 440 kB file
    std::ifstream in(kData + "/lidar/Haystack_Rock.las", std::ios::binary);
    std::string las((std::istreambuf_iterator<char>(in)), {});
    const uint32_t n = 4000000000u;
    for (int i = 0; i < 4; ++i) las[size_t(107 + i)] = char((n >> (8 * i)) & 0xff);
    std::ofstream((d / "huge_count.las").string(), std::ios::binary) << las;
  }
  auto limited = [&](const std::string& args) {
    const std::string err = (d / "err.txt").string();
    const std::string cmd = "bash -c 'ulimit -v 1500000; exec " + std::string(SKYREG_BINARY) + " " + args + "' 2>" + err +
                            " >/dev/null";
    const int status = std::system(cmd.c_str());
    std::ifstream e(err);
    return std::make_pair(WIFEXITED(status) ? WEXITSTATUS(status) : -1, std::string(std::istreambuf_iterator<char>(e), {}));
  };
  auto [code1, err1] = limited("info " + (d / "huge_shape.npz").string());
  EXPECT_EQ(code1, 1) << err1;  // info reads the prediction's arrays to describe it
  EXPECT_NE(err1.find("truncated .npy data"), std::string::npos) << err1;
  auto [code2, err2] = limited("eval --gt " + kData + "/eval_cases/gt/chicago/a_noise.npz --pred " +
                               (d / "huge_shape.npz").string());
  EXPECT_EQ(code2, 1) << err2;
  EXPECT_NE(err2.find("huge_shape.npz"), std::string::npos) << err2;
  auto [code3, err3] = limited("info " + (d / "huge.safetensors").string());
  EXPECT_EQ(code3, 1) << err3;
  EXPECT_NE(err3.find("past the end"), std::string::npos) << err3;
  auto [code4, err4] = limited("info " + (d / "huge_count.las").string());
  EXPECT_EQ(code4, 1) << err4;
  EXPECT_NE(err4.find("claims 4000000000 points but the file holds only 21932"), std::string::npos) << err4;
}
