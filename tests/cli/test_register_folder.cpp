// skyreg register --query FOLDER: a flight's photos against one reference, as a user runs it.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "cli/cli_util.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/json.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {
fs::path scratch() { return test::scratch_dir("skyreg_test_register_folder"); }

test::CliResult run(const std::string& args) {
  return test::run_shell(std::string(SKYREG_BINARY) + " " + args, (scratch() / "stderr.txt").string());
}

std::vector<std::vector<std::string>> read_csv(const fs::path& p) {  // no quoted commas but the message's
  std::vector<std::vector<std::string>> rows;
  std::ifstream in(p);
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> f;
    std::string cur;
    bool quoted = false;
    for (char ch : line) {
      if (ch == '"') quoted = !quoted;
      else if (ch == ',' && !quoted) f.push_back(cur), cur.clear();
      else cur += ch;
    }
    f.push_back(cur);
    rows.push_back(f);
  }
  return rows;
}
}  // namespace

TEST(RegisterFolder, RegistersEveryPhotoGoesOnAfterABadOneAndResumes) {
  const fs::path d = scratch() / "synth", flight = scratch() / "flight", out = scratch() / "out";
  ASSERT_EQ(run("synth -q --preset demo --views 3 --seed 20261222 --out " + d.string()).code, 0);
  const fs::path q = d / "scene_000/queries", ref = d / "scene_000/reference";
  fs::create_directories(flight / "100MEDIA");
  fs::copy_file(q / "query_000.png", flight / "DJI_0001.png");
  fs::copy_file(q / "query_001.png", flight / "DJI_0002.png");
  fs::copy_file(q / "query_002.png", flight / "100MEDIA/DJI_0003.png");
  write_text_atomically((flight / "DJI_0004.JPG").string(), "not a JPEG");  // a photo cut short
  write_text_atomically((flight / "DJI_0005.MP4").string(), "video");        // not a photo
  write_text_atomically((flight / "._DJI_0001.png").string(), "AppleDouble");  // macOS's copy of its metadata
  fs::create_symlink(fs::absolute(q / "query_000.png"), flight / "LINK.png");   // named by the link, not its target
  const std::string cmd = "register --query " + flight.string() + " --reference " + (ref / "tile.tif").string() +
                          " --dem " + (ref / "dsm.tif").string() + " --method pnp-dem --out " + out.string();
  test::CliResult r = run(cmd);
  EXPECT_EQ(r.code, 1) << r.err;  // one photo was not registered
  EXPECT_NE(r.err.find("left out: 1 .mp4, 1 hidden"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("1 of 5 photos were not registered"), std::string::npos) << r.err;
  EXPECT_NE(r.out.find("registered 4 of 5 photos"), std::string::npos) << r.out;
  EXPECT_TRUE(fs::is_directory(out / "LINK"));
  EXPECT_FALSE(fs::exists(scratch() / "synth/scene_000/queries/query_000"));  // nothing beside the link's target

  // index.csv: one line per photo, in order, with its place.
  const auto rows = read_csv(out / "index.csv");
  ASSERT_EQ(rows.size(), 6u);
  EXPECT_EQ(rows[0][0], "photo");
  const std::vector<std::pair<std::string, std::string>> want = {
      {"100MEDIA/DJI_0003.png", "query_002"}, {"DJI_0001.png", "query_000"}, {"DJI_0002.png", "query_001"}};
  for (size_t i = 0; i < want.size(); ++i) {
    SCOPED_TRACE(want[i].first);
    ASSERT_EQ(rows[i + 1].size(), 9u);
    EXPECT_EQ(rows[i + 1][0], want[i].first);
    EXPECT_EQ(rows[i + 1][1], "registered");
    const fs::path folder = out / rows[i + 1][2];
    EXPECT_EQ(folder, out / fs::path(want[i].first).replace_extension());
    for (const char* f : {"latlon.npz", "latlon.tif", "mosaic.tif", "footprint.geojson", "summary.json"})
      EXPECT_TRUE(fs::exists(folder / f)) << f;
    // The photo's own registration: near its truth (the synthetic view it is a copy of).
    const fs::path js = scratch() / (want[i].second + ".json");
    ASSERT_EQ(run("eval -q --gt " + (q / (want[i].second + ".npz")).string() + " --pred " + (folder / "latlon.npz").string() +
                  " --json " + js.string()).code, 0);
    EXPECT_LT(io::read_json(js.string())["dense"]["mean_ge_m"].get<double>(), 2.0);
    const auto s = io::read_json((folder / "summary.json").string());
    EXPECT_NEAR(std::stod(rows[i + 1][5]), s["median_gps"]["lat_deg"].get<double>(), 1e-6);
  }
  EXPECT_EQ(rows[4][0], "DJI_0004.JPG");
  EXPECT_EQ(rows[4][1], "failed");
  EXPECT_NE(rows[4][8].find("not a readable image"), std::string::npos) << rows[4][8];
  EXPECT_EQ(rows[5][0], "LINK.png");
  EXPECT_EQ(rows[5][1], "registered");

  // footprints.geojson: every registered photo's outline, named.
  const auto fc = io::read_json((out / "footprints.geojson").string());
  ASSERT_EQ(fc["features"].size(), 4u);
  EXPECT_EQ(fc["features"][1]["properties"]["photo"], "DJI_0001.png");
  EXPECT_EQ(fc["features"][1]["properties"]["status"], "registered");
  EXPECT_EQ(fc["features"][1]["geometry"], io::read_json((out / "DJI_0001/footprint.geojson").string())["features"][0]["geometry"]);
  // mosaic.vrt: the three mosaics as one raster, each drawn only where it has pixels.
  const io::GeoRaster vrt = io::read_georaster((out / "mosaic.vrt").string());
  ASSERT_EQ(vrt.bands.size(), 4u);
  cv::Mat covered = cv::Mat::zeros(vrt.height, vrt.width, CV_8U);
  for (const char* m : {"DJI_0001", "DJI_0002", "100MEDIA/DJI_0003", "LINK"}) {
    const io::GeoRaster one = io::read_georaster((out / m / "mosaic.tif").string());
    ASSERT_EQ(one.width, vrt.width);  // all on the tile's grid
    covered |= one.bands[3] > 0;
  }
  EXPECT_GT(cv::countNonZero(covered), 1000);
  EXPECT_EQ(cv::countNonZero((vrt.bands[3] > 0) != covered), 0);
  const io::GeoRaster last = io::read_georaster((out / "DJI_0002/mosaic.tif").string());  // a later photo is on top
  const cv::Mat top = last.bands[3] > 0;
  cv::Mat diff;
  cv::compare(vrt.bands[0], last.bands[0], diff, cv::CMP_NE);
  cv::Mat link_covered = io::read_georaster((out / "LINK/mosaic.tif").string()).bands[3] > 0;
  EXPECT_EQ(cv::countNonZero(diff & top & ~link_covered), 0);

  // The bad photo removed, the same command again (a default written out is the same option): only
  // what is not registered is done.
  const auto before = fs::last_write_time(out / "DJI_0001/summary.json");
  fs::remove(flight / "DJI_0004.JPG");
  r = run(cmd + " --ratio 0.80 -q");
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("registered 4 of 4 photos (4 by an earlier run)"), std::string::npos) << r.out;
  EXPECT_EQ(fs::last_write_time(out / "DJI_0001/summary.json"), before);
  EXPECT_EQ(read_csv(out / "index.csv").size(), 5u);
  // A photo only touched has not changed: kept. One replaced by another photo is registered again, even
  // with an older modification time than its summary (`cp -p` of another card's copy).
  fs::last_write_time(flight / "DJI_0002.png", fs::last_write_time(out / "DJI_0002/summary.json") + std::chrono::seconds(5));
  r = run(cmd);
  EXPECT_NE(r.out.find("registered 4 of 4 photos (4 by an earlier run)"), std::string::npos) << r.out;
  fs::copy_file(q / "query_002.png", flight / "DJI_0002.png", fs::copy_options::overwrite_existing);
  fs::last_write_time(flight / "DJI_0002.png", fs::last_write_time(out / "DJI_0002/summary.json") - std::chrono::hours(24));
  r = run(cmd);
  EXPECT_NE(r.out.find("registered 4 of 4 photos (3 by an earlier run)"), std::string::npos) << r.out;
  EXPECT_EQ(io::read_json((out / "DJI_0002/summary.json").string())["query_file"]["bytes"].get<uint64_t>(),
            fs::file_size(q / "query_002.png"));
  fs::copy_file(q / "query_001.png", flight / "DJI_0002.png", fs::copy_options::overwrite_existing);
  r = run(cmd + " -q");
  EXPECT_NE(r.out.find("registered 4 of 4 photos (3 by an earlier run)"), std::string::npos) << r.out;
  // One edited in place, its size and modification time kept (a byte in its middle, which leaves it
  // no readable PNG): registered again, failed, and its earlier outputs (another file's) go.
  {
    const fs::path photo = flight / "DJI_0002.png";
    const auto when = fs::last_write_time(photo);
    std::string bytes = read_text_file(photo.string());
    ASSERT_GT(bytes.size(), 3u << 16);  // the middle is outside the first and last 64 KiB
    bytes[bytes.size() / 2] = char(~bytes[bytes.size() / 2]);
    std::ofstream(photo, std::ios::binary | std::ios::trunc) << bytes;
    fs::last_write_time(photo, when);
  }
  r = run(cmd);
  EXPECT_EQ(r.code, 1) << r.err;
  const auto after = read_csv(out / "index.csv");
  ASSERT_EQ(after.size(), 5u);
  EXPECT_EQ(after[3][0], "DJI_0002.png");
  EXPECT_EQ(after[3][1], "failed");
  EXPECT_EQ(after[3][4], "");  // no pixels of the earlier registration
  EXPECT_FALSE(fs::exists(out / "DJI_0002/summary.json"));
  EXPECT_FALSE(fs::exists(out / "DJI_0002/latlon.npz"));
  fs::copy_file(q / "query_001.png", flight / "DJI_0002.png", fs::copy_options::overwrite_existing);

  // Other options, or another folder of photos, into the same --out would mix two registrations.
  r = run("register --query " + flight.string() + " --reference " + (ref / "tile.tif").string() + " --dem " +
          (ref / "dsm.tif").string() + " --method homography --out " + out.string());
  test::expect_one_error_line(r, "other options (method=homography; was method=pnp-dem)");
  const fs::path other = scratch() / "other_flight";
  fs::create_directories(other);
  fs::copy_file(q / "query_001.png", other / "DJI_0001.png");
  r = run("register --query " + other.string() + " --reference " + (ref / "tile.tif").string() + " --dem " +
          (ref / "dsm.tif").string() + " --method pnp-dem --out " + out.string());
  test::expect_one_error_line(r, "query=" + fs::weakly_canonical(other).string());
}

// What a folder run leaves out, and an earlier run that registered nothing (a misspelt reference).
TEST(RegisterFolder, EarlierOutputsAreNoPhotosAndAFailedStartCanBeCorrected) {
  const fs::path d = scratch() / "synth_center", flight = scratch() / "flight_center";
  ASSERT_EQ(run("synth -q --preset demo --views 1 --size 128x96 --tile-px 200 --seed 4 --out " + d.string()).code, 0);
  fs::create_directories(flight);
  fs::copy_file(d / "scene_000/queries/query_000.png", flight / "A.png");
  const std::string tile = (d / "scene_000/reference/tile.tif").string();
  const std::string typo = " --reference " + tile + "x --method center --out " + (flight / "res").string();
  test::CliResult r = run("register --query " + flight.string() + typo);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("no such file"), std::string::npos) << r.err;
  r = run("register --query " + flight.string() + " --reference " + tile + " --method center --out " +
          (flight / "res").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("registered 1 of 1 photos"), std::string::npos) << r.out;
  // A second run into another folder: the first run's outputs (inside the photos' folder) are none of them.
  r = run("register --query " + flight.string() + " --reference " + tile + " --method center --out " +
          (flight / "res2").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("registered 1 of 1 photos"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("left out: 1 earlier outputs"), std::string::npos) << r.err;
}

TEST(RegisterFolder, BadFoldersAreRefusedBeforeAnyWork) {
  const fs::path flight = scratch() / "bad_flight", empty = scratch() / "empty_flight";
  fs::create_directories(flight);
  fs::create_directories(empty);
  write_text_atomically((empty / "notes.txt").string(), "x");
  write_text_atomically((flight / "a.png").string(), "x");
  write_text_atomically((flight / "a.jpg").string(), "x");
  const std::string tail = " --reference tile.tif --method homography --out ";
  test::expect_one_error_line(run("register --query " + empty.string() + tail + (scratch() / "o1").string()),
                              "holds no photos");
  test::expect_one_error_line(run("register --query " + flight.string() + tail + (scratch() / "o2").string()),
                              "holds a.jpg and a.png, whose outputs would share");
  test::expect_one_error_line(run("register --query " + flight.string() + " --query-npz x.npz" + tail +
                                  (scratch() / "o3").string()), "--query-npz is the ground truth of one photo");
  test::expect_one_error_line(run("register --query " + empty.string() + tail + empty.string()),
                              "is the --query folder");
  // Point maps from the ground truth, which a folder has none of: refused before any photo.
  test::expect_one_error_line(run("register --query " + flight.string() + " --reference tile.tif --method pointmap --out " +
                                  (scratch() / "o4").string()), "--backbone oracle makes its point maps from");
  // A photo whose outputs would be named like the run's own files.
  write_text_atomically((empty / "index.csv.jpg").string(), "x");
  test::expect_one_error_line(run("register --query " + empty.string() + tail + (scratch() / "o5").string()),
                              "whose outputs would share");
  fs::remove(empty / "index.csv.jpg");
  fs::create_directories(empty / "mosaic.vrt");
  write_text_atomically((empty / "mosaic.vrt/a.jpg").string(), "x");
  test::expect_one_error_line(run("register --query " + empty.string() + tail + (scratch() / "o6").string()),
                              "into a folder named like the run's own mosaic.vrt");
  fs::remove_all(empty / "mosaic.vrt");
  const fs::path used = scratch() / "used";
  fs::create_directories(used);
  write_text_atomically((used / "mine.txt").string(), "x");
  fs::remove(flight / "a.jpg");
  test::expect_one_error_line(run("register --query " + flight.string() + tail + used.string()),
                              "holds files but no register.json");
  EXPECT_TRUE(fs::exists(used / "mine.txt"));
}

// A homography no camera explains is said to be unverified (summary.json, stderr, index.csv): on this
// fresh urban set those were the ones far off. Seed 20261224, made after the rule was written.
TEST(RegisterFolder, HomographiesNoCameraExplainsAreMarkedUnverified) {
  const fs::path d = scratch() / "urban", flight = d / "scene_000/queries", out = scratch() / "urban_out";
  ASSERT_EQ(run("synth -q --preset urban --views 5 --seed 20261224 --out " + d.string()).code, 0);
  const fs::path ref = d / "scene_000/reference";
  const test::CliResult r = run("register --query " + flight.string() + " --reference " + (ref / "tile.tif").string() +
                                " --dem " + (ref / "dsm.tif").string() + " --method homography --out " + out.string());
  EXPECT_EQ(r.code, 0) << r.err;  // unverified is registered, with a warning
  int unverified = 0;
  for (const auto& row : read_csv(out / "index.csv")) {
    if (row[0] == "photo") continue;
    SCOPED_TRACE(row[0]);
    const fs::path folder = out / row[2];
    const nlohmann::json s = io::read_json((folder / "summary.json").string());
    EXPECT_EQ(row[1] == "unverified", s.contains("unverified"));
    const fs::path js = scratch() / "urban_eval.json";
    ASSERT_EQ(run("eval -q --gt " + (flight / (row[2] + ".npz")).string() + " --pred " + (folder / "latlon.npz").string() +
                  " --json " + js.string()).code, 0);
    const double ge = io::read_json(js.string())["dense"]["mean_ge_m"].get<double>();
    if (row[1] == "unverified") {
      ++unverified;
      EXPECT_GT(ge, 5.0);
      EXPECT_NE(r.err.find("warning: " + (flight / row[0]).string() + ": the registered lat/lon are unverified"),
                std::string::npos) << r.err;
      EXPECT_NE(row[8].find("no pinhole camera explains them"), std::string::npos) << row[8];
    } else {
      EXPECT_EQ(row[1], "registered");
      EXPECT_LT(ge, 35.0);
    }
  }
  EXPECT_EQ(unverified, 2);  // views 3 and 4 (317 m and 15 m off)
  // In mosaic.vrt they are drawn first, under the registered ones.
  const std::string vrt = read_text_file((out / "mosaic.vrt").string());
  EXPECT_LT(vrt.find("query_004/mosaic.tif"), vrt.find("query_000/mosaic.tif"));
  EXPECT_LT(vrt.find("query_003/mosaic.tif"), vrt.find("query_000/mosaic.tif"));
  const auto fc = io::read_json((out / "footprints.geojson").string());
  EXPECT_EQ(fc["features"][3]["properties"]["status"], "unverified");
}
