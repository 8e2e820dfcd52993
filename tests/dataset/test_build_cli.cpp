// `skyreg build` end to end: resume rebuilds exactly what is missing, shards add up to one run, the
// output feeds `skyreg bench` unchanged, and bad input gives one clear error line or a counted skip.
#include <gtest/gtest.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>

#include "build_fixture.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

fs::path root() { return fs::path(test::temp_path("build_cli", "x")).parent_path(); }

// Two LAS files (west and east of the city centre) and two tiles splitting the reference likewise.
const fs::path& inputs() {
  static const fs::path d = [] {
    const fs::path p = root() / "inputs";
    fs::create_directories(p / "las");
    fs::create_directories(p / "tiles");
    const test::City c;
    test::write_survey((p / "las/west.las").string(), test::survey(c, 130, 1.5, 0, [](double x, double) { return x < 0; }));
    test::write_survey((p / "las/east.las").string(), test::survey(c, 130, 1.5, 0, [](double x, double) { return x >= 0; }));
    const synth::OrthoTile t = c.renderer.render_tile(160, synth::satellite_lighting(1), 1);
    test::write_tile(t, 0, 80, (p / "tiles/west.tif").string());
    test::write_tile(t, 80, 160, (p / "tiles/east.tif").string());
    return p;
  }();
  return d;
}

test::CommandResult run(const std::string& args) { return test::run_skyreg(args, (root() / "stderr.txt").string()); }

std::string build_args(const fs::path& out) {
  return "build -q --las " + (inputs() / "las").string() + " --tiles " + (inputs() / "tiles").string() + " --out " +
         out.string() + " --per-tile 2 --size 96x64 --seed 3";
}

// Every file under `dir` (relative path -> bytes).
std::map<std::string, std::string> snapshot(const fs::path& dir) {
  std::map<std::string, std::string> m;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) m[fs::relative(e.path(), dir).string()] = test::file_bytes(e.path().string());
  return m;
}

void expect_one_error_line(const test::CommandResult& r, const std::string& needle) {
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_EQ(r.err.rfind("skyreg: error:", 0), 0u) << r.err;
  EXPECT_TRUE(contains(r.err, needle)) << r.err;
}

}  // namespace

TEST(BuildCli, ResumeRebuildsOnlyTheMissingQueryAndBenchReadsTheOutput) {
  const fs::path out = root() / "resume";
  fs::remove_all(out);
  test::CommandResult r = run(build_args(out));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "2 tile(s) in this shard (0 already complete), 4 queries built, 0 existing skipped, 0 skipped")) << r.out;
  const auto first = snapshot(out);
  ASSERT_TRUE(first.count("east/queries/query_001.npz"));
  std::map<std::string, fs::file_time_type> times;
  for (const auto& [rel, bytes] : first) times[rel] = fs::last_write_time(out / rel);

  fs::remove(out / "east/queries/query_001.npz");
  r = run(build_args(out));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "(1 already complete), 1 queries built, 3 existing skipped")) << r.out;
  const auto second = snapshot(out);
  EXPECT_TRUE(first == second) << "the rebuilt query has the same bytes, and nothing else changed";
  for (const auto& [rel, t] : times) {
    const bool rewritten = rel.rfind("east/queries/query_001.", 0) == 0 || rel == "east/scene.json" || rel == "manifest.json";
    if (!rewritten) {
      EXPECT_EQ(fs::last_write_time(out / rel), t) << rel << " was written again";
    }
  }
  r = run(build_args(out));
  EXPECT_TRUE(contains(r.out, "(2 already complete), 0 queries built, 4 existing skipped")) << r.out;

  // The built folder is a benchmark: the oracle point-map registration recovers the ground truth.
  r = run("bench -q --data " + out.string() + " --split all --methods pointmap,center --out " + (root() / "bench").string());
  ASSERT_EQ(r.code, 0) << r.err;
  const auto e = io::read_json((root() / "bench/pointmap/eval.json").string());
  EXPECT_EQ(e["dense"]["evaluated"].get<int>(), 4);
  EXPECT_LT(e["dense"]["mean_ge_m"].get<double>(), 1.0);
}

TEST(BuildCli, KilledWithSigkillAndRestartedEqualsAnUninterruptedRun) {
  const fs::path ref = root() / "kill_ref", out = root() / "kill";
  fs::remove_all(ref);
  fs::remove_all(out);
  auto args = [](const fs::path& o) {
    return "build -q --las " + (inputs() / "las").string() + " --tiles " + (inputs() / "tiles").string() +
           " --out " + o.string() + " --per-tile 6 --size 192x128 --seed 3 --threads 1";
  };
  ASSERT_EQ(run(args(ref)).code, 0);
  auto queries = [&] {
    size_t n = 0;
    std::error_code ec;
    for (fs::recursive_directory_iterator it(out, ec), end; !ec && it != end; it.increment(ec))
      n += it->path().extension() == ".npz" && it->path().filename().string().rfind("query_", 0) == 0;
    return n;
  };
  const bool killed = test::kill_when(std::string(SKYREG_BINARY) + " " + args(out), [&] { return queries() >= 2; });
  EXPECT_TRUE(killed) << "build finished before it could be killed";
  const test::CommandResult r = run(args(out));
  ASSERT_EQ(r.code, 0) << r.err;
  if (killed) {
    EXPECT_TRUE(contains(r.out, "existing skipped")) << r.out;
    EXPECT_FALSE(contains(r.out, " 0 existing skipped")) << "the restart rebuilt finished queries: " << r.out;
  }
  auto without_temporaries = [](std::map<std::string, std::string> m) {
    for (auto it = m.begin(); it != m.end();)
      it = fs::path(it->first).filename().string().rfind(".tmp-", 0) == 0 ? m.erase(it) : std::next(it);
    return m;
  };
  EXPECT_TRUE(without_temporaries(snapshot(out)) == snapshot(ref)) << "the resumed folder differs from one run";
}

TEST(BuildCli, TwoShardsTogetherEqualOneRun) {
  const fs::path one = root() / "one", split = root() / "split";
  fs::remove_all(one);
  fs::remove_all(split);
  ASSERT_EQ(run(build_args(one)).code, 0);
  test::CommandResult r = run(build_args(split) + " --shard 0/2");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "1 tile(s) in this shard")) << r.out;
  EXPECT_TRUE(io::read_json((split / "manifest.json").string())["incomplete"].size() == 1);
  r = run(build_args(split) + " --shard 1/2");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto a = snapshot(one), b = snapshot(split);
  EXPECT_EQ(a.size(), b.size());
  for (const auto& [rel, bytes] : a) EXPECT_TRUE(b.count(rel) && b.at(rel) == bytes) << rel;
  EXPECT_EQ(io::read_json((split / "manifest.json").string())["pairs"].size(), 4u);
}

TEST(BuildCli, ACameraLookingAtTheSkyIsACountedSkip) {
  const fs::path out = root() / "sky", cams = root() / "sky.csv";
  fs::remove_all(out);
  // The city centre is at 41.8781, -87.6298; one camera looks 30 degrees up, one 50 degrees down.
  std::ofstream(cams) << "name,lat,lon,alt,yaw,pitch,roll,fov\n"
                         "up,41.8780,-87.6300,300,0,-30,0,40\n"
                         "down,41.8780,-87.6300,300,0,50,0,40\n"
                         "far,40.0,-80.0,300,0,50,0,40\n";
  const std::string args = "build -q --las " + (inputs() / "las").string() + " --tiles " + (inputs() / "tiles").string() +
                           " --size 96x64 --cameras " + cams.string() + " --out ";
  const test::CommandResult r = run(args + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(r.err.empty()) << r.err;
  EXPECT_TRUE(contains(r.out, "1 queries built, 0 existing skipped, 2 skipped")) << r.out;
  EXPECT_TRUE(contains(r.out, "(up): no ray hits the LiDAR surface (the camera looks at the sky")) << r.out;
  EXPECT_TRUE(contains(r.out, "far: outside every tile")) << r.out;
  const auto m = io::read_json((out / "manifest.json").string());
  EXPECT_EQ(m["pairs"].size(), 1u);
  ASSERT_EQ(m["skipped"].size(), 2u);
  EXPECT_EQ(m["skipped"][1]["camera_name"], "up");
  EXPECT_TRUE(contains(m["skipped"][1]["reason"].get<std::string>(), "sky"));
  // --uncompressed stores the same arrays without deflate.
  ASSERT_EQ(run(args + (out / "stored").string() + " --uncompressed").code, 0);
  const std::string a = (out / "west/queries/query_001.npz").string(), b = (out / "stored/west/queries/query_001.npz").string();
  EXPECT_GT(fs::file_size(b), fs::file_size(a) * 3 / 2);
  const io::EvalNpz ea = io::read_eval_npz(a), eb = io::read_eval_npz(b);
  ASSERT_EQ(ea.gps.lat.size(), eb.gps.lat.size());
  EXPECT_EQ(std::memcmp(ea.gps.lat.ptr(), eb.gps.lat.ptr(), ea.gps.lat.size() * sizeof(double)), 0);  // NaN holes too
}

TEST(BuildCli, DroneImagesArePairedByCameraName) {
  const fs::path out = root() / "images", imgs = root() / "drone", cams = root() / "named.csv";
  fs::remove_all(out);
  fs::create_directories(imgs);
  const cv::Mat photo(64, 96, CV_8UC3, cv::Scalar(10, 200, 30));
  io::write_image((imgs / "DJI_0001.jpg").string(), photo);
  io::write_image((imgs / "DJI_0002.png").string(), cv::Mat(10, 10, CV_8UC3, cv::Scalar(0, 0, 0)));
  std::ofstream(cams) << "name,lat,lon,alt,yaw,pitch,roll,fov\n"
                         "DJI_0001,41.8780,-87.6300,300,0,50,0,40\n"
                         "DJI_0002,41.8780,-87.6300,300,90,50,0,40\n"
                         "DJI_0003,41.8780,-87.6300,300,180,50,0,40\n";
  const test::CommandResult r = run("build -q --las " + (inputs() / "las").string() + " --tiles " +
                                    (inputs() / "tiles").string() + " --size 96x64 --cameras " + cams.string() +
                                    " --images " + imgs.string() + " --out " + out.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "2 queries built, 0 existing skipped, 1 skipped")) << r.out;
  EXPECT_TRUE(contains(r.out, "DJI_0002.png is 10x10 but the camera is 96x64")) << r.out;
  // The user's image (converted to PNG; a JPEG of one flat colour decodes to about that colour).
  const cv::Mat q0 = io::read_image_bgr((out / "west/queries/query_000.png").string());
  EXPECT_LT(cv::norm(q0, photo, cv::NORM_INF), 4.0);
  // Without an image: the stand-in, the reference draped over the surface.
  const auto m = io::read_json((out / "manifest.json").string());
  ASSERT_EQ(m["scenes"][1]["name"], "west");  // tiles in sorted order: east, west
  const auto& queries = m["scenes"][1]["queries"];
  ASSERT_EQ(queries.size(), 2u);
  EXPECT_TRUE(contains(queries[0]["image_source"].get<std::string>(), "DJI_0001.jpg"));
  EXPECT_EQ(queries[1]["image_source"], "draped reference");
  EXPECT_EQ(queries[1]["camera"]["name"], "DJI_0003");
}

TEST(BuildCli, BadInputGivesOneClearErrorLine) {
  const fs::path d = root() / "bad";
  fs::create_directories(d / "empty");
  const std::string tiles = " --tiles " + (inputs() / "tiles").string() + " --out " + (d / "out").string();
  // No LAS file at all.
  expect_one_error_line(run("build --las " + (d / "empty").string() + tiles), "no LAS files found");
  // A corrupt header.
  std::ofstream(d / "corrupt.las", std::ios::binary) << std::string("LASF") + std::string(60, '\0');
  expect_one_error_line(run("build --las " + (d / "corrupt.las").string() + tiles), "corrupt.las: truncated LAS header");
  // A CRS PROJ does not know: the GeoKey's EPSG code 32616 patched to 30000 (no such code).
  dataset::LasWriteOptions o12;
  o12.version_minor = 2;
  o12.point_format = 1;
  o12.crs = "EPSG:32616";
  std::string las = dataset::las_bytes({dataset::LasPoint{}}, o12);
  const std::string code("\x68\x7f", 2);  // 32616 little-endian
  const size_t at = las.find(code, 227);
  ASSERT_NE(at, std::string::npos);
  las.replace(at, 2, std::string("\x30\x75", 2));  // 30000
  std::ofstream(d / "unknown_crs.las", std::ios::binary) << las;
  expect_one_error_line(run("build --las " + (d / "unknown_crs.las").string() + tiles), "unknown_crs.las: CRS 'EPSG:30000' not understood by PROJ");
  // No CRS at all: the hint names the override.
  dataset::LasWriteOptions none;
  none.version_minor = 2;
  none.point_format = 0;
  std::ofstream(d / "no_crs.las", std::ios::binary) << dataset::las_bytes({dataset::LasPoint{}}, none);
  expect_one_error_line(run("build --las " + (d / "no_crs.las").string() + tiles), "no_crs.las: LAS file has no usable CRS");
  // A tile without georeferencing (a plain TIFF).
  io::write_image((d / "plain.tif").string(), cv::Mat(20, 20, CV_8UC3, cv::Scalar(1, 2, 3)));
  expect_one_error_line(run("build --las " + (inputs() / "las").string() + " --tiles " + (d / "plain.tif").string() +
                            " --out " + (d / "out").string()),
                        "plain.tif: has no georeferencing");
  // A malformed camera file names its line.
  std::ofstream(d / "cams.csv") << "name,lat,lon,alt,yaw,pitch,fov\nA,41.9,-87.6,abc,0,45,50\n";
  expect_one_error_line(run("build --las " + (inputs() / "las").string() + tiles + " --cameras " + (d / "cams.csv").string()),
                        "cams.csv:2: column 'alt': 'abc' is not a number");
  EXPECT_FALSE(fs::exists(d / "out" / "manifest.json")) << "nothing is written for bad input";
}
