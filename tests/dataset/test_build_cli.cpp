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
  EXPECT_TRUE(contains(r.out, "2 tile(s) in this shard (0 already complete), 4 queries built, 0 existing kept, 0 skipped")) << r.out;
  const auto first = snapshot(out);
  ASSERT_TRUE(first.count("east/queries/query_001.npz"));
  std::map<std::string, fs::file_time_type> times;
  for (const auto& [rel, bytes] : first) times[rel] = fs::last_write_time(out / rel);

  fs::remove(out / "east/queries/query_001.npz");
  r = run(build_args(out));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "(1 already complete), 1 queries built, 3 existing kept")) << r.out;
  const auto second = snapshot(out);
  EXPECT_TRUE(first == second) << "the rebuilt query has the same bytes, and nothing else changed";
  for (const auto& [rel, t] : times) {
    const bool rewritten = rel.rfind("east/queries/query_001.", 0) == 0 || rel == "east/scene.json" || rel == "manifest.json";
    if (!rewritten) {
      EXPECT_EQ(fs::last_write_time(out / rel), t) << rel << " was written again";
    }
  }
  r = run(build_args(out));
  EXPECT_TRUE(contains(r.out, "(2 already complete), 0 queries built, 4 existing kept")) << r.out;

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
    EXPECT_TRUE(contains(r.out, "existing kept")) << r.out;
    EXPECT_FALSE(contains(r.out, " 0 existing kept")) << "the restart rebuilt finished queries: " << r.out;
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
  EXPECT_TRUE(contains(r.out, "1 queries built, 0 existing kept, 2 skipped")) << r.out;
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
  EXPECT_TRUE(contains(r.out, "2 queries built, 0 existing kept, 1 skipped")) << r.out;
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

namespace {
// Band 1 of a DSM as floats, NaN where unknown.
std::vector<float> dsm_heights(const fs::path& dsm) {
  const io::GeoRaster r = io::read_georaster(dsm.string());
  cv::Mat f;
  r.bands.at(0).convertTo(f, CV_32F);
  return std::vector<float>(f.begin<float>(), f.end<float>());
}
}  // namespace

// A LAS file that states no CRS, in metres east/north but heights in US survey feet, next to one
// that states its own (UTM, metres): `--las-crs EPSG:32616+6360` reads the first's heights in feet
// (it read them as metres, 3.28x too high) and leaves the second's CRS alone (it replaced it).
TEST(BuildCli, LasCrsIsForFilesThatStateNoneAndItsVerticalPartGivesTheirHeightUnit) {
  const fs::path in = root() / "feet_inputs", ref = root() / "feet_ref", out = root() / "feet";
  fs::remove_all(in);
  fs::remove_all(ref);
  fs::remove_all(out);
  fs::create_directories(in);
  fs::copy_file(inputs() / "las/west.las", in / "west.las");
  const test::City c;
  std::vector<dataset::LasPoint> east = test::survey(c, 130, 1.5, 0, [](double x, double) { return x >= 0; });
  const double ft_us = 1200.0 / 3937.0;
  for (auto& p : east) p.z /= ft_us;
  dataset::LasWriteOptions o;  // no CRS
  dataset::write_las((in / "east.las").string(), east, o);
  const std::string common = " --tiles " + (inputs() / "tiles").string() + " --per-tile 2 --size 96x64 --seed 3 -q";
  ASSERT_EQ(run("build --las " + (inputs() / "las").string() + " --out " + ref.string() + common).code, 0);
  const test::CommandResult r = run("build --las " + in.string() + " --las-crs EPSG:32616+6360 --out " + out.string() + common);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.err, "1 LAS file(s) state no CRS: read in --las-crs EPSG:32616+6360")) << r.err;
  EXPECT_TRUE(contains(r.err, "1 LAS file(s) state a CRS of their own (EPSG:32616)")) << r.err;
  const test::CommandResult forced = run("build --las " + in.string() + " --las-crs EPSG:32616+6360 --las-crs-force --out " +
                                         (root() / "feet_forced").string() + common);
  ASSERT_EQ(forced.code, 0) << forced.err;
  EXPECT_TRUE(contains(forced.err, "1 LAS file(s) state a CRS of their own, replaced by --las-crs")) << forced.err;
  for (const char* tile : {"west", "east"}) {
    const std::vector<float> want = dsm_heights(ref / tile / "reference/dsm.tif"),
                             got = dsm_heights(out / tile / "reference/dsm.tif");
    ASSERT_EQ(want.size(), got.size());
    size_t known = 0;
    double worst = 0;
    for (size_t i = 0; i < want.size(); ++i) {
      EXPECT_EQ(std::isnan(want[i]), std::isnan(got[i])) << tile << " " << i;
      if (std::isnan(want[i]) || std::isnan(got[i])) continue;
      ++known;
      worst = std::max(worst, double(std::abs(want[i] - got[i])));
    }
    EXPECT_GT(known, want.size() / 2) << tile;
    EXPECT_LT(worst, 0.05) << tile << ": the heights in feet were not read as feet";
  }
  // Without a vertical part the horizontal CRS's unit (metres here) is taken, and --las-z-unit says
  // otherwise (for every file that states no vertical unit: the east one alone here).
  const std::string east_only = "build --las " + (in / "east.las").string() + " --tiles " +
                                (inputs() / "tiles/east.tif").string() + " --per-tile 1 --size 96x64 -q --las-crs ";
  ASSERT_EQ(run(east_only + "EPSG:32616+6360 --out " + (root() / "feet_v").string()).code, 0);
  const test::CommandResult z = run(east_only + "EPSG:32616 --las-z-unit ftUS --out " + (root() / "feet_z").string());
  ASSERT_EQ(z.code, 0) << z.err;
  const std::vector<float> v = dsm_heights(root() / "feet_v/east/reference/dsm.tif"),
                           zu = dsm_heights(root() / "feet_z/east/reference/dsm.tif");
  ASSERT_EQ(v.size(), zu.size());
  for (size_t i = 0; i < v.size(); ++i)
    if (!std::isnan(v[i]) || !std::isnan(zu[i])) {
      ASSERT_NEAR(v[i], zu[i], 1e-3) << i;
    }
  expect_one_error_line(run("build --las " + in.string() + " --las-crs EPSG:32616 --las-z-unit yards --out " +
                            (root() / "feet_bad").string() + common), "--las-z-unit must be m, ft or ftUS");
}

// A re-run after LAS files were added rebuilds the tiles they reach, a tile skipped for want of
// LiDAR included, and ends as one run with all the files; a run that builds nothing is an error.
TEST(BuildCli, AddedLasFilesRebuildTheTilesTheyReach) {
  const fs::path out = root() / "added", ref = root() / "added_ref";
  fs::remove_all(out);
  fs::remove_all(ref);
  const std::string tiles = " --tiles " + (inputs() / "tiles").string() + " --per-tile 2 --size 96x64 --seed 3 --margin 0 -q";
  ASSERT_EQ(run("build --las " + (inputs() / "las").string() + " --out " + ref.string() + tiles).code, 0);
  // The west file alone, with no margin: the east tile is skipped or built from a sliver.
  test::CommandResult r = run("build --las " + (inputs() / "las/west.las").string() + " --out " + out.string() + tiles);
  ASSERT_EQ(r.code, 0) << r.err;
  r = run("build --las " + (inputs() / "las").string() + " --out " + out.string() + tiles);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "rebuilt: their inputs changed")) << r.out;
  EXPECT_TRUE(snapshot(out) == snapshot(ref)) << "the re-run differs from one run with all the LAS files";
  // The same files elsewhere (another mount, a copy with new times) are the same inputs: kept.
  const fs::path moved = root() / "added_moved_las";
  fs::remove_all(moved);
  fs::copy(inputs() / "las", moved);
  r = run("build --las " + moved.string() + " --out " + out.string() + tiles);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "(2 already complete)")) << r.out;
  // A folder built before inputs were recorded resumes as built from these.
  for (const char* tile : {"west", "east"}) {
    const std::string sj = (out / tile / "scene.json").string();
    nlohmann::json rec = io::read_json(sj);
    rec.erase("inputs");
    io::write_json(sj, rec);
  }
  r = run("build --las " + (inputs() / "las").string() + " --out " + out.string() + tiles);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "(2 already complete)")) << r.out;
  // Nothing to build from: the east LAS file alone against the west tile, no margin.
  const test::CommandResult none = run("build --las " + (inputs() / "las/east.las").string() + " --tiles " +
                                       (inputs() / "tiles/west.tif").string() + " --out " + (root() / "added_none").string() +
                                       " --per-tile 1 --size 96x64 --margin 0 -q");
  EXPECT_EQ(none.code, 1) << none.out << none.err;
  EXPECT_TRUE(contains(none.err, "nothing was built")) << none.err;
  EXPECT_TRUE(contains(none.out, "skipped west")) << none.out;
}

// LAS headers that misstate their points: bounds left at zero (the bounds are read from the points,
// and the tile is built as from a correct header) and a count below the records that follow (said).
TEST(BuildCli, LasHeadersWithEmptyBoundsOrTooFewPointsAreReadOrSaid) {
  const fs::path in = root() / "header_inputs";
  fs::remove_all(in);
  fs::create_directories(in / "zero");
  fs::create_directories(in / "few");
  std::string las = test::file_bytes((inputs() / "las/west.las").string());
  const auto put_f64 = [](std::string& b, size_t at, double v) { std::memcpy(&b[at], &v, 8); };
  std::string zero = las;
  for (size_t at = 179; at < 227; at += 8) put_f64(zero, at, 0.0);  // max/min x, y, z
  std::ofstream((in / "zero/west.las").string(), std::ios::binary) << zero;
  std::string few = las;
  uint64_t count = 0;
  std::memcpy(&count, &few[247], 8);  // LAS 1.4: the 64-bit count
  ASSERT_GT(count, 100u);
  count /= 2;
  std::memcpy(&few[247], &count, 8);
  std::ofstream((in / "few/west.las").string(), std::ios::binary) << few;
  const std::string rest = " --tiles " + (inputs() / "tiles/west.tif").string() + " --per-tile 1 --size 96x64 -q --out ";
  ASSERT_EQ(run("build --las " + (inputs() / "las/west.las").string() + rest + (root() / "hdr_ref").string()).code, 0);
  test::CommandResult r = run("build --las " + (in / "zero").string() + rest + (root() / "hdr_zero").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.err, "have empty x/y bounds in their headers")) << r.err;
  const std::vector<float> z = dsm_heights(root() / "hdr_zero/west/reference/dsm.tif"),
                           want = dsm_heights(root() / "hdr_ref/west/reference/dsm.tif");
  ASSERT_EQ(z.size(), want.size());
  for (size_t i = 0; i < z.size(); ++i) ASSERT_TRUE(z[i] == want[i] || (std::isnan(z[i]) && std::isnan(want[i]))) << i;
  r = run("build --las " + (in / "few").string() + rest + (root() / "hdr_few").string());  // may build nothing
  EXPECT_TRUE(contains(r.err, "1 LAS file(s) hold more point records than their headers count")) << r.err;
}

// `info` on LAS files: a CRS without an EPSG code by its name (not 43 lines of WKT), degrees to 7
// decimals (3 were 100 m), and a file without projection records said plainly.
TEST(BuildCli, InfoNamesALasFilesCrsAndGivesDegreesInFull) {
  const fs::path d = root() / "info_las";
  fs::create_directories(d);
  dataset::LasPoint p;
  p.x = -87.6298765;
  p.y = 41.8781234;
  p.z = 180;
  dataset::LasWriteOptions o;
  o.scale = Eigen::Vector3d::Constant(1e-7);
  o.crs = "EPSG:4326";
  dataset::write_las((d / "geo.las").string(), {p}, o);
  o.scale = Eigen::Vector3d::Constant(0.01);
  o.crs = "+proj=tmerc +lat_0=0 +lon_0=-87 +k=0.9996 +x_0=500000 +y_0=0 +ellps=WGS84 +units=m +type=crs";
  p.x = 500000;
  p.y = 4600000;
  dataset::write_las((d / "custom.las").string(), {p}, o);
  o.crs.clear();
  dataset::write_las((d / "none.las").string(), {p}, o);
  test::CommandResult r = run("info " + (d / "geo.las").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "bounds: x -87.6298765 .. -87.6298765, y 41.8781234")) << r.out;
  r = run("info " + (d / "custom.las").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "(no EPSG code) (from wkt)")) << r.out;
  EXPECT_LT(std::count(r.out.begin(), r.out.end(), '\n'), 12) << r.out;
  r = run("info " + (d / "none.las").string());
  EXPECT_TRUE(contains(r.out, "CRS: none usable (the file has no projection records)")) << r.out;
  r = run("info " + std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock.laz");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(contains(r.out, "Haystack_Rock.laz: LAZ (compressed LAS) 1.2, point format 0 (20-byte records), 21932 points\n"
                              "compression: LASzip 3.5r0, pointwise, chunks of 5000 points (POINT10 v2)\n"
                              "CRS: EPSG:3645 (from geotiff), vertical EPSG:5703")) << r.out;
}

TEST(BuildCli, ARealLazBuildsWhatItsLasBuildsAndATwinBesideItIsReadOnce) {
  // The real Haystack Rock survey as stored (LAS) and as LASzip compresses it (LAZ), under an RGB
  // orthophoto in the survey's own CRS (Oregon North, metres), made with GDAL through the writer.
  const fs::path d = root() / "laz";
  const std::string data = std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock";
  for (const char* sub : {"las", "laz", "both"}) fs::create_directories(d / sub);
  fs::copy_file(data + ".las", d / "las/Haystack_Rock.las", fs::copy_options::overwrite_existing);
  fs::copy_file(data + ".laz", d / "laz/Haystack_Rock.laz", fs::copy_options::overwrite_existing);
  fs::copy_file(data + ".las", d / "both/Haystack_Rock.las", fs::copy_options::overwrite_existing);
  fs::copy_file(data + ".laz", d / "both/Haystack_Rock.laz", fs::copy_options::overwrite_existing);
  io::GeoRaster ortho;
  ortho.width = 740;
  ortho.height = 690;
  ortho.geotransform = {2230735, 0.5, 0, 252413, 0, -0.5};
  ortho.has_geotransform = true;
  ortho.crs_wkt = "EPSG:3645";
  cv::RNG rng(1);
  for (int b = 0; b < 3; ++b) {
    cv::Mat m(ortho.height, ortho.width, CV_8U);
    rng.fill(m, cv::RNG::UNIFORM, 0, 256);
    ortho.bands.push_back(m);
  }
  io::write_geotiff((d / "ortho.tif").string(), ortho);
  std::map<std::string, std::map<std::string, std::string>> outputs;
  for (const char* sub : {"las", "laz", "both"}) {
    const fs::path out = d / (std::string("out_") + sub);
    fs::remove_all(out);
    const test::CommandResult r = run("build -q --las " + (d / sub).string() + " --tiles " + (d / "ortho.tif").string() +
                                      " --out " + out.string() + " --per-tile 2 --size 96x64 --seed 3");
    ASSERT_EQ(r.code, 0) << sub << ": " << r.err;
    const nlohmann::json manifest = io::read_json((out / "manifest.json").string());
    EXPECT_EQ(manifest.dump().find(sub == std::string("laz") ? "Haystack_Rock.las" : "Haystack_Rock.laz\""),
              std::string::npos) << sub;
    if (sub == std::string("both")) {
      EXPECT_TRUE(contains(r.err, "1 LAZ file(s) have an uncompressed copy with as many points beside them, which is "
                                  "read instead (e.g. " + (d / "both/Haystack_Rock.laz").string() + ")")) << r.err;
    }
    for (auto& [name, bytes] : snapshot(out))
      if (fs::path(name).extension() != ".json") outputs[sub][name] = bytes;  // the JSON names the inputs
  }
  ASSERT_GE(outputs["las"].size(), 6u);  // DSM, tile, tile GPS, two queries' depth/GPS and images
  EXPECT_TRUE(outputs["las"].count("ortho/reference/dsm.tif"));
  EXPECT_TRUE(outputs["laz"] == outputs["las"]);
  EXPECT_TRUE(outputs["both"] == outputs["las"]);
}
