// References as users have them, made in the test with GDAL and exiv2: tiles in UTM, in a BoundCRS
// and in US survey feet, a DSM at 5x the tile's pixel size in another CRS, a VRT mosaic, a tile
// without a DSM, a county-size mosaic read around a prior, drone photos with EXIF GPS and DJI XMP,
// and the bad inputs among them. Each registration is compared with the EPSG:4326 twin of its scene.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <exiv2/exiv2.hpp>
#include <opencv2/core.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

#include "skyreg/core/fs.hpp"
#include "skyreg/io/drone_metadata.hpp"
#include "skyreg/geo/distance.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/recon/tile_reference.hpp"
#include "cli/cli_util.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {
using Result = test::CliResult;
using test::expect_one_error_line;

fs::path scratch() { return test::scratch_dir("skyreg_test_real_refs"); }

Result sh(const std::string& cmd) { return test::run_shell(cmd, (scratch() / "stderr.txt").string()); }
Result run(const std::string& args) { return sh(std::string(SKYREG_BINARY) + " " + args); }
std::string q(const std::string& s) { return "'" + s + "'"; }

bool have_gdal_tools() { return std::system("command -v gdalwarp gdal_translate gdalbuildvrt cs2cs >/dev/null 2>&1") == 0; }

// Seed 4's single scene is in Chicago (UTM 16N; Illinois East state plane).
const char* kUtm = "EPSG:32616";
const char* kFeet = "EPSG:3435+6360";  // NAD83 / Illinois East (ftUS) + NAVD88 height (ftUS)
// UTM 16 on the international ellipsoid with a TOWGS84 shift (~100 m): GDAL reads it as a BoundCRS.
const char* kBound =
    "+proj=tmerc +lat_0=0 +lon_0=-87 +k=0.9996 +x_0=500000 +y_0=0 +ellps=intl +towgs84=-87,-98,-121,0,0,0,0 "
    "+units=m +no_defs +type=crs";

// One scene of `preset` with one view, its tile on `crs`'s grid ("" for EPSG:4326), made once per process.
fs::path scene(const std::string& crs, const std::string& preset = "urban") {
  static std::map<std::string, fs::path> made;
  const std::string key = preset + " " + crs;
  if (auto it = made.find(key); it != made.end()) return it->second;
  const fs::path d = scratch() / ("scene_" + std::to_string(made.size()));
  const Result r = run("synth -q --preset " + preset + " --scenes 1 --views 1 --seed 4 --out " + d.string() +
                       (crs.empty() ? "" : " --tile-crs " + q(crs)));
  EXPECT_EQ(r.code, 0) << r.err;
  made[key] = d;
  return d;
}
fs::path ref_dir(const fs::path& d) { return d / "scene_000/reference"; }
std::string query_png(const fs::path& d) { return (d / "scene_000/queries/query_000.png").string(); }
std::string query_npz(const fs::path& d) { return (d / "scene_000/queries/query_000.npz").string(); }

struct Registered {
  bool ok = false;
  double ge_m = NAN;
  nlohmann::json summary;
  std::string err;
};
// register + eval: the mean pixel-wise error of `method` against the scene's ground truth.
Registered register_and_eval(const fs::path& d, const std::string& reference, const std::string& extra,
                             const std::string& method, const std::string& tag, std::string query = "") {
  if (query.empty()) query = query_png(d);
  Registered g;
  const fs::path out = scratch() / ("out_" + tag + "_" + method);
  const std::string backbone = method == "pointmap" ? " --backbone oracle" : "";
  const Result r = run("register --query " + query + " --reference " + reference + " " + extra + " --method " +
                       method + backbone + " --query-npz " + query_npz(d) + " --out " + out.string());
  g.err = r.err;
  if (fs::exists(out / "summary.json")) g.summary = io::read_json((out / "summary.json").string());
  if (r.code != 0) return g;
  const std::string e = (out / "eval.json").string();
  const Result ev = run("eval -q --gt " + query_npz(d) + " --pred " + (out / "latlon.npz").string() + " --json " + e);
  if (ev.code != 0) return g;
  g.ok = true;
  g.ge_m = io::read_json(e)["dense"]["mean_ge_m"].get<double>();
  return g;
}

// As accurate as the EPSG:4326 twin: within 0.5 m or 50% of its error, whichever is larger (the two
// tiles are two renderings of one scene on different grids, so their errors differ by a little).
void expect_like_twin(const Registered& got, const Registered& twin, const std::string& what) {
  ASSERT_TRUE(twin.ok) << what << " (twin): " << twin.err;
  ASSERT_TRUE(got.ok) << what << ": " << got.err;
  EXPECT_LT(got.ge_m, std::max(twin.ge_m + 0.5, 1.5 * twin.ge_m)) << what << ": " << got.ge_m << " m vs " << twin.ge_m;
}

const char* kMethods[] = {"homography", "pnp-dem", "pointmap"};

std::map<std::string, Registered> twin_results() {
  static std::map<std::string, Registered> twin;
  if (twin.empty()) {
    const fs::path d = scene("");
    for (const char* m : kMethods)
      twin[m] = register_and_eval(d, (ref_dir(d) / "tile.tif").string(),
                                  "--dem " + (ref_dir(d) / "dsm.tif").string(), m, "twin");
  }
  return twin;
}

void expect_projected_tile_registers_like_its_twin(const std::string& crs, const std::string& tag) {
  const fs::path d = scene(crs);
  const auto twin = twin_results();
  for (const char* m : kMethods) {
    const Registered g = register_and_eval(d, (ref_dir(d) / "tile.tif").string(),
                                           "--dem " + (ref_dir(d) / "dsm.tif").string(), m, tag);
    expect_like_twin(g, twin.at(m), tag + " " + m);
    ASSERT_TRUE(g.summary.contains("reference_grid")) << g.summary.dump();
    EXPECT_EQ(g.summary["reference_grid"]["scale"].get<double>(), 1.0);  // never resampled
    EXPECT_FALSE(g.summary["surface"]["warped_onto_tile_grid"].get<bool>());
  }
}

// The lat/lon synth gave a tile pixel, against PROJ's own cs2cs: the grid's CRS is honoured
// (datum shift and units included), independently of skyreg's code.
void expect_tile_pixel_matches_cs2cs(const fs::path& d, const std::string& crs) {
  const io::GeoRaster t = io::read_georaster((ref_dir(d) / "tile.tif").string(), false);
  const io::LatLonMap gps = io::read_prediction_npz((ref_dir(d) / "tile_gps.npz").string());
  for (const auto& [u, v] : {std::pair<int, int>{0, 0}, {t.width - 1, t.height / 2}, {t.width / 3, t.height - 1}}) {
    const cv::Point2d p = t.pixel_center_to_crs(u, v);
    // cs2cs takes a PROJ string as separate words before +to.
    std::string source = crs;
    if (crs[0] == '+') {
      if (const size_t k = source.find(" +type=crs"); k != std::string::npos) source.erase(k, 10);
      source += " +to";
    } else {
      source = q(crs);
    }
    char cmd[768];
    std::snprintf(cmd, sizeof cmd, "echo %.6f %.6f 0 | cs2cs -f %%.10f %s EPSG:4326", p.x, p.y, source.c_str());
    const Result r = sh(cmd);
    ASSERT_EQ(r.code, 0) << r.err;
    double lat = NAN, lon = NAN;
    std::istringstream(r.out) >> lat >> lon;
    EXPECT_NEAR(gps.lat(v, u), lat, 1e-8) << crs << " pixel " << u << "," << v;  // 1 mm
    EXPECT_NEAR(gps.lon(v, u), lon, 1e-8) << crs << " pixel " << u << "," << v;
  }
}
}  // namespace

TEST(RealReferences, AUtmTileRegistersLikeItsLatLonTwin) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  expect_tile_pixel_matches_cs2cs(scene(kUtm), kUtm);
  expect_projected_tile_registers_like_its_twin(kUtm, "utm");
}

TEST(RealReferences, ABoundCrsTileIsNotTakenForDegreesAndKeepsItsDatumShift) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kBound);
  // GDAL reads the file's CRS as a BoundCRS (TOWGS84): skyreg info says so.
  const Result info = run("info " + (ref_dir(d) / "tile.tif").string());
  ASSERT_EQ(info.code, 0) << info.err;
  EXPECT_NE(info.out.find("with a datum shift to WGS 84"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("projected, metre"), std::string::npos) << info.out;
  expect_tile_pixel_matches_cs2cs(d, kBound);
  expect_projected_tile_registers_like_its_twin(kBound, "bound");
}

TEST(RealReferences, ATileInUsSurveyFeetWithHeightsInFeetRegistersLikeItsTwin) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kFeet);
  expect_tile_pixel_matches_cs2cs(d, "EPSG:3435");
  // The DSM holds feet (US survey) and says so; its heights are the metres of the twin's DSM.
  const io::GeoRaster dsm = io::read_georaster((ref_dir(d) / "dsm.tif").string());
  const io::GeoRaster twin = io::read_georaster((ref_dir(scene("")) / "dsm.tif").string());
  EXPECT_EQ(dsm.unit, "US survey foot");
  double fmax = 0, mmax = 0;
  cv::minMaxLoc(dsm.bands[0], nullptr, &fmax);
  cv::minMaxLoc(twin.bands[0], nullptr, &mmax);
  EXPECT_NEAR(fmax * 1200.0 / 3937.0, mmax, 0.5);
  expect_projected_tile_registers_like_its_twin(kFeet, "feet");
  const Registered g = register_and_eval(d, (ref_dir(d) / "tile.tif").string(),
                                         "--dem " + (ref_dir(d) / "dsm.tif").string(), "pnp-dem", "feet_unit");
  EXPECT_EQ(g.summary["surface"]["unit_from"], "band unit") << g.summary.dump();
  EXPECT_NEAR(g.summary["surface"]["unit_m"].get<double>(), 1200.0 / 3937.0, 1e-12);
  // A state-plane DSM that declares no height unit and no vertical CRS (GDAL's GeoTIFF reports the
  // vertical CRS's unit as the band's, so the CRS is cut to its horizontal part): its heights are
  // taken in its axes' unit, US survey feet, and summary.json says it assumed so.
  io::GeoRaster bare = dsm;
  bare.unit.clear();
  bare.crs_wkt = "EPSG:3435";
  const std::string bare_path = (ref_dir(d) / "dsm_no_unit.tif").string();
  io::write_geotiff(bare_path, bare);
  ASSERT_TRUE(io::read_georaster(bare_path, false).unit.empty());
  const Registered v = register_and_eval(d, (ref_dir(d) / "tile.tif").string(), "--dem " + bare_path, "pnp-dem", "feet_bare");
  EXPECT_NE(v.summary["surface"]["unit_from"].get<std::string>().find("assumed like its horizontal axes"),
            std::string::npos)
      << v.summary.dump();
  EXPECT_NEAR(v.summary["surface"]["unit_m"].get<double>(), 1200.0 / 3937.0, 1e-12);
  expect_like_twin(v, twin_results().at("pnp-dem"), "feet, unit assumed from the axes");
  // --dem-unit overrides, and is said to.
  const Registered w = register_and_eval(d, (ref_dir(d) / "tile.tif").string(),
                                         "--dem " + bare_path + " --dem-unit ftUS", "homography", "feet_told");
  EXPECT_EQ(w.summary["surface"]["unit_from"], "--dem-unit") << w.summary.dump();
}

TEST(RealReferences, ADsmAtFiveTimesThePixelSizeInAnotherCrsIsWarpedOntoTheTile) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  const std::string coarse = (ref_dir(d) / "dsm_3857_5m.tif").string();
  // Web Mercator metres at ~0.75 m on the ground here: 6.7 units are 5 ground metres (5x the tile's 1 m).
  Result r = sh("gdalwarp -q -overwrite -t_srs EPSG:3857 -tr 6.7 6.7 -r average -dstnodata -9999 " +
                (ref_dir(d) / "dsm.tif").string() + " " + coarse);
  ASSERT_EQ(r.code, 0) << r.err;
  // The twin: the EPSG:4326 tile with its DSM averaged to the same 5 m in its own CRS. A 5 m DSM
  // smooths the buildings' walls (pnp-dem: 0.3 m on the 1 m DSM, ~1.1 m on either 5 m one), so it
  // is that one the warp from another CRS must equal.
  const fs::path t4326 = scene("");
  const std::string twin_coarse = (ref_dir(t4326) / "dsm_4326_5m.tif").string();
  r = sh("gdalwarp -q -overwrite -t_srs EPSG:4326 -tr 0.0000604 0.00004497 -r average -dstnodata -9999 " +
         (ref_dir(t4326) / "dsm.tif").string() + " " + twin_coarse);
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* m : kMethods) {
    const Registered twin = register_and_eval(t4326, (ref_dir(t4326) / "tile.tif").string(), "--dem " + twin_coarse, m,
                                              "coarse_twin");
    const Registered g = register_and_eval(d, (ref_dir(d) / "tile.tif").string(), "--dem " + coarse, m, "coarse");
    expect_like_twin(g, twin, std::string("coarse DSM ") + m);
    EXPECT_TRUE(g.summary["surface"]["warped_onto_tile_grid"].get<bool>()) << g.summary.dump();
    // Its cells cover the tile but for a rim under one cell wide: those pixels are invalid, counted.
    const size_t uncovered = g.summary["surface"]["uncovered_pixels"].get<size_t>();
    EXPECT_LT(uncovered, size_t(4 * 500 * 5)) << uncovered;
  }
  // A DSM that covers half the tile leaves the rest invalid and counts it.
  const std::string half = (ref_dir(d) / "dsm_half.tif").string();
  const io::GeoRaster t = io::read_georaster((ref_dir(d) / "tile.tif").string(), false);
  char win[256];
  std::snprintf(win, sizeof win, "-srcwin 0 0 %d %d", t.width / 2, t.height);
  r = sh("gdal_translate -q " + std::string(win) + " " + (ref_dir(d) / "dsm.tif").string() + " " + half);
  ASSERT_EQ(r.code, 0) << r.err;
  const Registered g = register_and_eval(d, (ref_dir(d) / "tile.tif").string(), "--dem " + half, "homography", "half");
  ASSERT_FALSE(g.summary.is_null()) << g.err;
  const size_t uncovered = g.summary["surface"]["uncovered_pixels"].get<size_t>();
  EXPECT_NEAR(double(uncovered), t.width * t.height / 2.0, t.height * 2.0);
  EXPECT_NE(g.err.find("have no height"), std::string::npos) << g.err;
}

TEST(RealReferences, AVrtMosaicOfFourTilesGivesTheTilesOwnResult) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  const fs::path r = ref_dir(d);
  const io::GeoRaster t = io::read_georaster((r / "tile.tif").string(), false);
  std::string parts;
  for (int i = 0; i < 2; ++i)
    for (int j = 0; j < 2; ++j) {
      const std::string p = (r / ("part_" + std::to_string(i) + std::to_string(j) + ".tif")).string();
      char win[128];
      const int x0 = i * t.width / 2, y0 = j * t.height / 2;
      std::snprintf(win, sizeof win, "-srcwin %d %d %d %d", x0, y0, i ? t.width - x0 : t.width / 2,
                    j ? t.height - y0 : t.height / 2);
      ASSERT_EQ(sh("gdal_translate -q -co TILED=YES " + std::string(win) + " " + (r / "tile.tif").string() + " " + p).code, 0);
      parts += " " + p;
    }
  const std::string vrt = (r / "mosaic.vrt").string();
  ASSERT_EQ(sh("gdalbuildvrt -q " + vrt + parts).code, 0);
  for (const char* m : kMethods) {
    const fs::path a = scratch() / (std::string("vrt_") + m), b = scratch() / (std::string("tif_") + m);
    const std::string common = " --dem " + (r / "dsm.tif").string() + " --method " + m + " --query " + query_png(d) +
                               (std::string(m) == "pointmap" ? " --backbone oracle --query-npz " + query_npz(d) : "");
    ASSERT_EQ(run("register --reference " + vrt + common + " --out " + a.string()).code, 0) << m;
    ASSERT_EQ(run("register --reference " + (r / "tile.tif").string() + common + " --out " + b.string()).code, 0) << m;
    const io::LatLonMap x = io::read_prediction_npz((a / "latlon.npz").string()),
                        y = io::read_prediction_npz((b / "latlon.npz").string());
    ASSERT_EQ(x.lat.size(), y.lat.size());
    double worst = 0;
    for (size_t i = 0; i < x.lat.size(); ++i)
      if (x.valid.data[i] || y.valid.data[i]) worst = std::max(worst, std::abs(x.lat.data[i] - y.lat.data[i]));
    EXPECT_EQ(worst, 0.0) << m;  // the same pixels, the same grid: the same registration
    // The mosaic is written on the tile's own CRS and grid, so QGIS overlays it without reprojection.
    const io::GeoRaster mosaic = io::read_georaster((a / "mosaic.tif").string(), false);
    EXPECT_EQ(mosaic.width, t.width);
    for (int k = 0; k < 6; ++k) EXPECT_DOUBLE_EQ(mosaic.geotransform[size_t(k)], t.geotransform[size_t(k)]);
    EXPECT_NE(run("info " + (a / "mosaic.tif").string()).out.find("UTM zone 16N"), std::string::npos);
    // The footprint stays WGS 84 lon/lat (RFC 7946).
    const auto fp = io::read_json((a / "footprint.geojson").string());
    const auto& first = fp["features"][0]["geometry"]["coordinates"][0][0];
    EXPECT_NEAR(first[1].get<double>(), 41.878, 0.01);
    EXPECT_NEAR(first[0].get<double>(), -87.63, 0.01);
  }
}

TEST(RealReferences, WithoutADsmHomographyRunsAndTheThreeDMethodsTakeAGroundAltitude) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  // A flat scene (no relief, nothing above the ground): flat ground at its altitude is its surface,
  // so every method registers like the EPSG:4326 twin with its DSM.
  const fs::path d = scene(kUtm, "flat"), twin = scene("", "flat");
  const std::string tile = (ref_dir(d) / "tile.tif").string();
  const double ground = io::read_json((d / "manifest.json").string())["scenes"][0]["origin"][2].get<double>();
  char alt[64];
  std::snprintf(alt, sizeof alt, "--ground-alt %.3f", ground);
  for (const char* m : kMethods) {
    const Registered t = register_and_eval(twin, (ref_dir(twin) / "tile.tif").string(),
                                           "--dem " + (ref_dir(twin) / "dsm.tif").string(), m, "flat_twin");
    const std::string surface = std::string(m) == "homography" ? "" : alt;
    const Registered g = register_and_eval(d, tile, surface, m, "flat_nodsm");
    expect_like_twin(g, t, std::string("no DSM ") + m);
    EXPECT_EQ(g.summary["surface"]["kind"], std::string(m) == "homography" ? "none" : "flat") << g.summary.dump();
    if (surface.empty()) continue;
    EXPECT_NEAR(g.summary["surface"]["ground_alt_m"].get<double>(), ground, 1e-3);
  }
  // A 3D method without heights is refused before anything is read, with what to give instead;
  // nothing is written.
  const fs::path out = scratch() / "nodsm_pnp";
  const Result r = run("register --query " + query_png(d) + " --reference " + tile + " --method pnp-dem --out " +
                       out.string());
  expect_one_error_line(r, "--ground-alt");
  EXPECT_FALSE(fs::exists(out));
  // On the urban scene flat ground is only as good as the buildings' parallax allows.
  const fs::path u = scene(kUtm);
  const double urban_ground = io::read_json((u / "manifest.json").string())["scenes"][0]["origin"][2].get<double>();
  std::snprintf(alt, sizeof alt, "--ground-alt %.1f", urban_ground);
  const Registered f = register_and_eval(u, (ref_dir(u) / "tile.tif").string(), alt, "pnp-dem", "urban_flat");
  ASSERT_TRUE(f.ok) << f.err;
  EXPECT_LT(f.ge_m, 20.0);
}

// A county-size mosaic: a 30000 x 30000 px VRT with the scene's tile at its centre (GDAL reads
// only the blocks a window touches). Read around a prior it registers like the tile alone; read
// whole it is refused; a prior off it is refused.
TEST(RealReferences, ACountyMosaicIsReadAroundAPriorAndRefusedWhole) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  const fs::path r = ref_dir(d);
  const io::GeoRaster t = io::read_georaster((r / "tile.tif").string(), false);
  const int N = 30000, off = N / 2 - t.width / 2;
  const auto& g = t.geotransform;
  const std::string county = (r / "county.vrt").string();
  {
    std::ofstream v(county);
    v.precision(17);
    v << "<VRTDataset rasterXSize=\"" << N << "\" rasterYSize=\"" << N << "\">\n<SRS>" << kUtm << "</SRS>\n"
      << "<GeoTransform>" << g[0] - off * g[1] << ", " << g[1] << ", 0, " << g[3] - off * g[5] << ", 0, " << g[5]
      << "</GeoTransform>\n";
    for (int b = 1; b <= 3; ++b)
      v << "<VRTRasterBand dataType=\"Byte\" band=\"" << b << "\"><NoDataValue>0</NoDataValue><SimpleSource>"
        << "<SourceFilename relativeToVRT=\"0\">" << (r / "tile.tif").string() << "</SourceFilename><SourceBand>" << b
        << "</SourceBand><SrcRect xOff=\"0\" yOff=\"0\" xSize=\"" << t.width << "\" ySize=\"" << t.height
        << "\"/><DstRect xOff=\"" << off << "\" yOff=\"" << off << "\" xSize=\"" << t.width << "\" ySize=\""
        << t.height << "\"/></SimpleSource></VRTRasterBand>\n";
    v << "</VRTDataset>\n";
  }
  const auto manifest = io::read_json((d / "manifest.json").string());
  const double lat = manifest["scenes"][0]["origin"][0].get<double>(), lon = manifest["scenes"][0]["origin"][1].get<double>();
  char prior[128];
  std::snprintf(prior, sizeof prior, "--prior %.6f,%.6f,260", lat, lon);
  const Registered twin = register_and_eval(d, (r / "tile.tif").string(), "--dem " + (r / "dsm.tif").string(),
                                            "pnp-dem", "county_twin");
  const Registered w = register_and_eval(d, county, std::string(prior) + " --dem " + (r / "dsm.tif").string(), "pnp-dem",
                                         "county");
  expect_like_twin(w, twin, "county mosaic around the prior");
  const auto win = w.summary["reference_grid"]["window"];
  EXPECT_LT(win[2].get<int>(), 600) << w.summary.dump();  // a window of ~520 px, not the 30000 px mosaic
  EXPECT_EQ(w.summary["reference_grid"]["file_size"][0].get<int>(), N);
  // Read whole it is refused, saying how to read a part; a prior off the mosaic is refused too.
  const std::string common = " --query " + query_png(d) + " --dem " + (r / "dsm.tif").string() + " --method homography";
  const fs::path out = scratch() / "county_refused";
  expect_one_error_line(run("register --reference " + county + common + " --out " + out.string()), "--prior");
  expect_one_error_line(run("register --reference " + county + common + " --prior 10,20 --out " + out.string()),
                        "is outside the tile");
  EXPECT_FALSE(fs::exists(out));
  // A wider radius is read at a coarser resolution (--max-ref-side), from the file's overviews.
  std::snprintf(prior, sizeof prior, "--prior %.6f,%.6f,2000", lat, lon);
  const Registered coarse = register_and_eval(d, county, std::string(prior) + " --max-ref-side 1000 --dem " +
                                                             (r / "dsm.tif").string(),
                                              "homography", "county_coarse");
  ASSERT_FALSE(coarse.summary.is_null()) << coarse.err;
  EXPECT_NEAR(coarse.summary["reference_grid"]["scale"].get<double>(), 4.0, 0.1) << coarse.summary.dump();
}

namespace {
// The true camera of the scene's query (synth's manifest): focal and heading (azimuth of the optical
// axis plus the image's up direction, clockwise from north) in the scene's ENU frame.
struct TrueCamera {
  double focal_px = 0, heading_deg = 0, lat = 0, lon = 0;
};
TrueCamera true_camera(const fs::path& d) {
  const auto s = io::read_json((d / "manifest.json").string())["scenes"][0];
  const auto& c = s["queries"][0]["camera"];
  TrueCamera t;
  t.focal_px = c["K_colmajor"][0].get<double>();
  t.lat = c["center_lat_deg"].get<double>();
  t.lon = c["center_lon_deg"].get<double>();
  std::vector<double> m = c["cam2world_colmajor"].get<std::vector<double>>();
  // Camera axes in ECEF (columns of the rotation), then in ENU at the camera.
  const double la = t.lat * M_PI / 180, lo = t.lon * M_PI / 180;
  const double east[3] = {-std::sin(lo), std::cos(lo), 0};
  const double north[3] = {-std::sin(la) * std::cos(lo), -std::sin(la) * std::sin(lo), std::cos(la)};
  const auto col = [&](int k, const double* axis) { return m[4 * k] * axis[0] + m[4 * k + 1] * axis[1] + m[4 * k + 2] * axis[2]; };
  const double e = col(2, east) - col(1, east), n = col(2, north) - col(1, north);
  t.heading_deg = std::atan2(e, n) * 180 / M_PI;
  return t;
}

void write_exif(const std::string& path, const TrueCamera& c, double f35, double gimbal_yaw, bool malformed_gps = false) {
  Exiv2::XmpParser::initialize();
  auto image = Exiv2::ImageFactory::open(path);
  ASSERT_TRUE(image.get() != nullptr);
  image->readMetadata();
  Exiv2::ExifData& exif = image->exifData();
  exif["Exif.Image.Make"] = "DJI";
  exif["Exif.Image.Model"] = "FC6310";
  const auto dms = [](double a) {
    a = std::abs(a);
    const int d = int(a), m = int((a - d) * 60);
    const double s = ((a - d) * 60 - m) * 60;
    char b[96];
    std::snprintf(b, sizeof b, "%d/1 %d/1 %ld/10000", d, m, std::lround(s * 10000));
    return std::string(b);
  };
  Exiv2::URationalValue lat, lon;
  lat.read(malformed_gps ? "41/1 52/1" : dms(c.lat));
  lon.read(dms(c.lon));
  exif["Exif.GPSInfo.GPSLatitude"] = lat;
  exif["Exif.GPSInfo.GPSLatitudeRef"] = c.lat >= 0 ? "N" : "S";
  exif["Exif.GPSInfo.GPSLongitude"] = lon;
  exif["Exif.GPSInfo.GPSLongitudeRef"] = c.lon >= 0 ? "E" : "W";
  exif["Exif.GPSInfo.GPSAltitude"] = Exiv2::URational(2895, 10);
  exif["Exif.GPSInfo.GPSAltitudeRef"] = uint8_t(0);
  exif["Exif.Photo.FocalLength"] = Exiv2::URational(880, 100);
  exif["Exif.Photo.FocalLengthIn35mmFilm"] = uint16_t(std::lround(f35));
  Exiv2::XmpProperties::registerNs("http://www.dji.com/drone-dji/1.0/", "drone-dji");
  Exiv2::XmpData& xmp = image->xmpData();
  char b[64];
  std::snprintf(b, sizeof b, "%+.8f", c.lat);
  xmp["Xmp.drone-dji.GpsLatitude"] = std::string(b);
  std::snprintf(b, sizeof b, "%+.8f", c.lon);
  xmp["Xmp.drone-dji.GpsLongitude"] = std::string(b);
  xmp["Xmp.drone-dji.AbsoluteAltitude"] = "+289.50";
  xmp["Xmp.drone-dji.RelativeAltitude"] = "+110.20";
  std::snprintf(b, sizeof b, "%+.2f", gimbal_yaw);
  xmp["Xmp.drone-dji.GimbalYawDegree"] = std::string(b);
  xmp["Xmp.drone-dji.GimbalPitchDegree"] = "-62.30";
  xmp["Xmp.drone-dji.GimbalRollDegree"] = "+0.00";
  xmp["Xmp.drone-dji.FlightYawDegree"] = "+12.40";
  image->writeMetadata();
}

void erase_metadata(const std::string& path, std::initializer_list<const char*> keys) {
  auto image = Exiv2::ImageFactory::open(path);
  ASSERT_TRUE(image.get() != nullptr);
  image->readMetadata();
  for (const char* k : keys) {
    const std::string key = k;
    if (key.rfind("Xmp.", 0) == 0) {
      auto it = image->xmpData().findKey(Exiv2::XmpKey(key));
      if (it != image->xmpData().end()) image->xmpData().erase(it);
    } else {
      auto it = image->exifData().findKey(Exiv2::ExifKey(key));
      if (it != image->exifData().end()) image->exifData().erase(it);
    }
  }
  image->writeMetadata();
}

template <typename T>
void set_exif(const std::string& path, const char* key, const T& value) {
  auto image = Exiv2::ImageFactory::open(path);
  ASSERT_TRUE(image.get() != nullptr);
  image->readMetadata();
  image->exifData()[key] = value;
  image->writeMetadata();
}

void set_xmp(const std::string& path, const char* key, const std::string& value) {
  auto image = Exiv2::ImageFactory::open(path);
  ASSERT_TRUE(image.get() != nullptr);
  image->readMetadata();
  image->xmpData()[key] = value;
  image->writeMetadata();
}

double wrap180(double a) { return std::remainder(a, 360.0); }
// The UTM scene's first query as a drone photo: its folder, true camera, pixels, and the 35 mm
// equivalent focal length of that camera.
struct Photo {
  fs::path dir;
  TrueCamera camera;
  cv::Mat image;
  double f35;
};
Photo utm_photo() {
  Photo p;
  p.dir = scene(kUtm);
  p.camera = true_camera(p.dir);
  p.image = io::read_image_bgr(query_png(p.dir));
  p.f35 = p.camera.focal_px * std::hypot(36.0, 24.0) / std::hypot(double(p.image.cols), double(p.image.rows));
  return p;
}
}  // namespace

TEST(RealReferences, ADronePhotosExifAndDjiXmpAreShownAndUsedAsPriors) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const auto [d, c, img, f35] = utm_photo();
  const std::string jpg = (scratch() / "DJI_0042.JPG").string();
  io::write_image(jpg, img);
  write_exif(jpg, c, f35, c.heading_deg);
  const Result info = run("info " + jpg);
  ASSERT_EQ(info.code, 0) << info.err;
  char lat[32];
  std::snprintf(lat, sizeof lat, "lat %.5f", c.lat);
  EXPECT_NE(info.out.find(std::string("GPS: ") + lat), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("(EXIF GPS)"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("camera: DJI FC6310"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("relative altitude: 110.20 m"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("absolute altitude: 289.50 m"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("pitch -62.30"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("aircraft: yaw 12.40"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("focal length: 8.80 mm"), std::string::npos) << info.out;
  EXPECT_NE(info.out.find("35 mm equivalent"), std::string::npos) << info.out;

  // The priors from the photo: its GPS picks the window of the tile, its focal and heading bound
  // pnp-dem's search. With them it finds the camera; with a heading 180 degrees off it finds none.
  const std::string tile = (ref_dir(d) / "tile.tif").string(), dsm = (ref_dir(d) / "dsm.tif").string();
  const Registered p = register_and_eval(d, tile, "--dem " + dsm + " --prior exif,200 --focal exif --heading exif",
                                         "pnp-dem", "exif", jpg);
  ASSERT_TRUE(p.ok) << p.err;
  EXPECT_LT(p.ge_m, 1.0);
  EXPECT_EQ(p.summary["priors"]["position"]["from"], "EXIF GPS") << p.summary.dump();
  EXPECT_NEAR(p.summary["priors"]["focal"]["px"].get<double>(), c.focal_px, 0.02 * c.focal_px);
  EXPECT_NEAR(p.summary["focal_px"].get<double>(), c.focal_px, 0.05 * c.focal_px);
  EXPECT_EQ(p.summary["priors"]["heading"]["from"], "XMP drone-dji (gimbal)");
  EXPECT_LT(p.summary["reference_grid"]["window"][2].get<int>(), 500);  // a 400 m window of the 500 m tile
  // Without a radius, an oblique view's window reaches as far as its top edge sees: from the height
  // above take-off and the gimbal's pitch, with a quarter more. At -62.3 deg from 110.2 m that is
  // within the default 250 m; at -40 deg it is not.
  for (const double pitch : {-62.3, -40.0}) {
    const std::string oblique = (scratch() / "DJI_oblique.JPG").string();
    fs::copy_file(jpg, oblique, fs::copy_options::overwrite_existing);
    set_xmp(oblique, "Xmp.drone-dji.GimbalPitchDegree", std::to_string(pitch));
    const fs::path out = scratch() / "exif_reach";
    run("register --query " + oblique + " --reference " + tile + " --dem " + dsm +
        " --prior exif --method homography --out " + out.string());
    const nlohmann::json pos = io::read_json((out / "summary.json").string())["priors"]["position"];
    const double top = -pitch * M_PI / 180 - std::atan(img.rows / (2 * c.focal_px));
    const double reach = 1.25 * 110.2 / std::tan(top);
    EXPECT_NEAR(pos["radius_m"].get<double>(), std::max(250.0, reach), 0.03 * reach) << pos.dump();
    EXPECT_EQ(pos["radius_from"].get<std::string>().find("the view's reach") != std::string::npos, reach > 250)
        << pitch << ": " << pos.dump();
  }
  const std::string wrong = (scratch() / "DJI_0043.JPG").string();
  io::write_image(wrong, img);
  write_exif(wrong, c, f35, wrap180(c.heading_deg + 180));
  const fs::path out = scratch() / "exif_wrong_heading";
  const Result r = run("register --query " + wrong + " --reference " + tile + " --dem " + dsm +
                       " --method pnp-dem --heading exif --out " + out.string());
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_NE(r.err.find("registration failed"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("the search kept to cameras that --heading " +
                       std::to_string(int(std::lround(wrap180(c.heading_deg + 180)))) +
                       " deg (XMP drone-dji (gimbal)) allows: if that is not this photo's, try without it"),
            std::string::npos) << r.err;
  EXPECT_FALSE(io::read_json((out / "summary.json").string())["ok"].get<bool>());
  // The camera found agrees with a right photo's metadata; without the wrong yaw as a prior the camera
  // is found, and faces away from that yaw: said, as the metadata or the registration is wrong.
  EXPECT_LT(p.summary["metadata_check"]["gps_offset_m"].get<double>(), 5.0) << p.summary.dump();
  EXPECT_LT(std::abs(p.summary["metadata_check"]["heading_difference_deg"].get<double>()), 5.0);
  EXPECT_FALSE(p.summary.contains("unverified")) << p.summary["unverified"];
  const fs::path no_prior = scratch() / "exif_wrong_heading_no_prior";
  const Result unprimed = run("register --query " + wrong + " --reference " + tile + " --dem " + dsm +
                              " --method pnp-dem --out " + no_prior.string());
  ASSERT_EQ(unprimed.code, 0) << unprimed.err;
  const nlohmann::json u = io::read_json((no_prior / "summary.json").string());
  EXPECT_NEAR(std::abs(u["metadata_check"]["heading_difference_deg"].get<double>()), 180, 5) << u.dump();
  EXPECT_NE(u.value("unverified", "").find("from the photo's yaw (XMP drone-dji (gimbal))"), std::string::npos) << u.dump();
  EXPECT_NE(unprimed.err.find("unverified"), std::string::npos) << unprimed.err;
  // A photo whose GPS is off the tile: the error says the prior is the photo's own.
  const std::string far = (scratch() / "DJI_0044.JPG").string();
  io::write_image(far, img);
  auto elsewhere = c;
  elsewhere.lat += 0.5;
  write_exif(far, elsewhere, f35, c.heading_deg);
  expect_one_error_line(run("register --query " + far + " --reference " + tile + " --dem " + dsm +
                            " --method homography --prior exif --out " + (scratch() / "far").string()),
                        "the prior is the photo's own GPS (EXIF GPS)");
  // Without metadata nothing changes; asking for it from a photo that has none is a clear error.
  expect_one_error_line(run("register --query " + query_png(d) + " --reference " + tile + " --dem " + dsm +
                            " --method homography --prior exif --out " + (scratch() / "no_exif").string()),
                        "no GPS position");
  // A flight folder of both photos: each reads its own window around its own GPS; the far one fails
  // as it does alone, and the run goes on.
  const fs::path flight = scratch() / "flight", flight_out = scratch() / "flight_out";
  fs::create_directories(flight);
  fs::copy_file(jpg, flight / "DJI_0042.JPG", fs::copy_options::overwrite_existing);
  fs::copy_file(far, flight / "DJI_0044.JPG", fs::copy_options::overwrite_existing);
  fs::remove_all(flight_out);
  const Result batch = run("register --query " + flight.string() + " --reference " + tile + " --dem " + dsm +
                           " --prior exif,200 --focal exif --heading exif --method pnp-dem --out " + flight_out.string());
  EXPECT_EQ(batch.code, 1) << batch.err;
  const std::string index = read_text_file((flight_out / "index.csv").string());
  EXPECT_NE(index.find("DJI_0042.JPG,registered,DJI_0042,pnp-dem,"), std::string::npos) << index;
  EXPECT_NE(index.find("DJI_0044.JPG,failed,DJI_0044,"), std::string::npos) << index;
  EXPECT_NE(index.find("the prior is the photo's own GPS (EXIF GPS)"), std::string::npos) << index;
  const nlohmann::json s42 = io::read_json((flight_out / "DJI_0042/summary.json").string());
  EXPECT_EQ(s42["priors"]["position"]["from"], "EXIF GPS");
  EXPECT_EQ(s42["reference_grid"]["window"], p.summary["reference_grid"]["window"]);  // as it was alone
  EXPECT_NEAR(s42["median_gps"]["lat_deg"].get<double>(), p.summary["median_gps"]["lat_deg"].get<double>(), 1e-7);
}

TEST(RealReferences, SixteenBitAndTwelveBitQueriesRegisterLikeTheirEightBitImage) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  const cv::Mat img = io::read_image_bgr(query_png(d));
  cv::Mat sixteen, twelve;
  img.convertTo(sixteen, CV_16U, 257.0);  // full 16-bit range
  img.convertTo(twelve, CV_16U, 16.0);    // a 12-bit sensor's values in a 16-bit file
  const std::string p16 = (scratch() / "q16.png").string(), t16 = (scratch() / "q16.tif").string(),
                    t12 = (scratch() / "q12.tif").string();
  io::write_image(p16, sixteen);
  io::write_image(t16, sixteen);
  io::write_image(t12, twelve);
  EXPECT_TRUE(io::read_image_bgr(t16).size() == img.size());
  EXPECT_EQ(cv::norm(io::read_image_bgr(p16), img, cv::NORM_INF), 0.0);  // 16-bit: exactly the 8-bit image
  EXPECT_LE(cv::norm(io::read_image_bgr(t12), img, cv::NORM_INF), 1.0);  // 12-bit: scaled by its own range
  const std::string tile = (ref_dir(d) / "tile.tif").string(), dsm = (ref_dir(d) / "dsm.tif").string();
  const fs::path base = scratch() / "q8_out";
  ASSERT_EQ(run("register --query " + query_png(d) + " --reference " + tile + " --dem " + dsm +
                " --method homography --out " + base.string()).code, 0);
  for (const std::string& f : {p16, t16, t12}) {
    const fs::path out = scratch() / (fs::path(f).stem().string() + "_" + fs::path(f).extension().string().substr(1));
    const Result r = run("register --query " + f + " --reference " + tile + " --dem " + dsm + " --method homography --out " +
                         out.string());
    ASSERT_EQ(r.code, 0) << f << ": " << r.err;
    const auto a = io::read_json((out / "summary.json").string())["median_gps"],
               b = io::read_json((base / "summary.json").string())["median_gps"];
    EXPECT_NEAR(a["lat_deg"].get<double>(), b["lat_deg"].get<double>(), 1e-5) << f;
    EXPECT_NEAR(a["lon_deg"].get<double>(), b["lon_deg"].get<double>(), 1e-5) << f;
  }
}

// One clear line and exit 1 for each; a folder of earlier results keeps what it had.
TEST(RealReferences, BadReferencesAndMetadataGiveOneClearLineAndWriteNothing) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  const fs::path r = ref_dir(d);
  const std::string tile = (r / "tile.tif").string(), dsm = (r / "dsm.tif").string();
  const fs::path out = scratch() / "earlier";
  fs::create_directories(out);
  std::ofstream(out / "keep.txt") << "earlier results";
  const auto reg = [&](const std::string& args) {
    return run("register --query " + query_png(d) + " --method homography --out " + out.string() + " " + args);
  };
  // A tile without a CRS.
  io::GeoRaster t = io::read_georaster(tile);
  t.crs_wkt.clear();
  const std::string no_crs = (r / "no_crs.tif").string();
  io::write_geotiff(no_crs, t);
  expect_one_error_line(reg("--reference " + no_crs + " --dem " + dsm), "no_crs.tif: has no georeferencing (no CRS)");
  // A tile whose CRS is a local engineering grid, not on the Earth.
  t.crs_wkt = R"(LOCAL_CS["site grid",UNIT["metre",1],AXIS["X",EAST],AXIS["Y",NORTH]])";
  const std::string local = (r / "local.tif").string();
  io::write_geotiff(local, t);
  expect_one_error_line(reg("--reference " + local + " --dem " + dsm), "geographic or projected");
  // A DSM 100 km away.
  io::GeoRaster far = io::read_georaster(dsm);
  far.geotransform[0] += 100000;
  const std::string far_path = (r / "dsm_far.tif").string();
  io::write_geotiff(far_path, far);
  expect_one_error_line(reg("--reference " + tile + " --dem " + far_path), "does not overlap the tile");
  // A DSM without a CRS.
  far.crs_wkt.clear();
  io::write_geotiff(far_path, far);
  expect_one_error_line(reg("--reference " + tile + " --dem " + far_path), "dsm_far.tif: has no georeferencing");
  // A prior outside the tile, and malformed ones.
  expect_one_error_line(reg("--reference " + tile + " --dem " + dsm + " --prior 48.85,2.35"), "is outside the tile");
  expect_one_error_line(reg("--reference " + tile + " --dem " + dsm + " --prior 41.8,north"), "--prior must be LAT,LON");
  expect_one_error_line(reg("--reference " + tile + " --dem " + dsm + " --prior 95,10"), "latitude");
  expect_one_error_line(reg("--reference " + tile + " --dem " + dsm + " --dem-unit furlong"), "--dem-unit");
  // Corrupt EXIF: GPS tags of the wrong shape, and a photo whose EXIF segment is garbage.
  const TrueCamera c = true_camera(d);
  const cv::Mat img = io::read_image_bgr(query_png(d));
  const std::string bad_gps = (scratch() / "bad_gps.jpg").string();
  io::write_image(bad_gps, img);
  write_exif(bad_gps, c, 24, 0, /*malformed_gps=*/true);
  // A malformed tag hides none of the others: info lists it as unusable, and --prior exif, with the
  // XMP position gone too, says why it has none.
  const Result bad_info = run("info " + bad_gps);
  EXPECT_EQ(bad_info.code, 0) << bad_info.err;
  EXPECT_NE(bad_info.out.find("unusable: malformed EXIF Exif.GPSInfo.GPSLatitude"), std::string::npos) << bad_info.out;
  EXPECT_NE(bad_info.out.find("(XMP drone-dji)"), std::string::npos) << bad_info.out;
  erase_metadata(bad_gps, {"Xmp.drone-dji.GpsLatitude", "Xmp.drone-dji.GpsLongitude"});
  expect_one_error_line(
      run("register --query " + bad_gps + " --reference " + tile + " --dem " + dsm + " --method homography --prior exif --out " +
          out.string()),
      "no GPS position in its EXIF or XMP; malformed EXIF Exif.GPSInfo.GPSLatitude");
  const std::string garbage = (scratch() / "garbage_exif.jpg").string();
  {
    io::write_image(garbage, img);
    write_exif(garbage, c, 24, 0);
    std::fstream f(garbage, std::ios::in | std::ios::out | std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(f)), {});
    const size_t tiff = bytes.find("Exif\0\0", 0, 6);
    ASSERT_NE(tiff, std::string::npos);
    for (size_t i = tiff + 6; i < tiff + 6 + 8; ++i) bytes[i] = char(0xA5);  // the TIFF header: no byte order
    f.seekp(0);
    f.write(bytes.data(), std::streamsize(bytes.size()));
  }
  const Result g = run("info " + garbage);
  expect_one_error_line(g, "garbage_exif.jpg");
  EXPECT_NE(g.err.find("EXIF"), std::string::npos) << g.err;
  // Nothing of the above wrote a file; the earlier result is still there.
  size_t files = 0;
  for (const auto& e : fs::directory_iterator(out)) files += e.is_regular_file();
  EXPECT_EQ(files, 1u);
  EXPECT_TRUE(fs::exists(out / "keep.txt"));
}

// A real LAS tile (Haystack Rock, Oregon North in metres): its extent and centre in lat/lon through
// PROJ, where cs2cs puts them (`echo 2230921.68 252240.44 0 | cs2cs EPSG:3645 EPSG:4326`).
TEST(RealReferences, InfoGivesALasFilesExtentAndCentreInLatLon) {
  const Result r = run("info " + std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock.las");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("extent in lat/lon"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("centre       lat 45.8845721, lon -123.9675814"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("south-west   lat 45.8829765, lon -123.9698409"), std::string::npos) << r.out;
}

// An RGBA orthophoto's alpha band masks its imagery; a fourth band that is not alpha (near
// infrared, as NAIP's) masks nothing; nodata in every colour band masks a pixel. A JPEG-compressed
// orthophoto keeps its collar in an internal mask (its pixels there are JPEG's near-black): the mask
// masks it, at full resolution and read smaller from the mask's overviews, in a COG too.
TEST(RealReferences, AnAlphaBandOrInternalMaskMasksTheTileAndANearInfraredBandDoesNot) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  io::GeoRaster t = io::read_georaster((ref_dir(d) / "tile.tif").string());
  cv::Mat fourth(t.height, t.width, CV_8U, cv::Scalar(255));
  fourth(cv::Rect(0, 0, t.width / 4, t.height)).setTo(0);  // the left quarter transparent (or NIR 0)
  t.bands.push_back(fourth);
  t.band_names.push_back("");
  const std::string four = (scratch() / "four.tif").string(), rgbn = (scratch() / "rgbn.tif").string(),
                    rgba = (scratch() / "rgba.tif").string();
  io::write_geotiff(four, t);
  ASSERT_EQ(sh("gdal_translate -q -colorinterp red,green,blue,undefined " + four + " " + rgbn).code, 0);
  ASSERT_EQ(sh("gdal_translate -q -colorinterp red,green,blue,alpha " + four + " " + rgba).code, 0);
  EXPECT_EQ(io::read_georaster(rgba, false).alpha_band, 4);
  EXPECT_EQ(io::read_georaster(rgbn, false).alpha_band, 0);
  const std::string dsm = (ref_dir(d) / "dsm.tif").string();
  const auto valid = [&](const std::string& tile) {
    recon::TileOptions o;
    o.tile = tile;
    o.dsm = dsm;
    const recon::GeoReference r = recon::load_tile_reference(o, geo::EarthModel::sphere());
    size_t n = 0;
    for (const uint8_t v : r.valid.data) n += v;
    return n;
  };
  const size_t all = valid((ref_dir(d) / "tile.tif").string());
  const size_t quarter = size_t(t.width / 4) * size_t(t.height);
  EXPECT_EQ(valid(rgbn), all);
  EXPECT_EQ(valid(rgba), all - quarter);
  // The same transparency as a JPEG GeoTIFF's internal mask, and in a JPEG COG with overviews.
  const std::string masked = (scratch() / "masked_jpeg.tif").string(), cog = (scratch() / "masked_cog.tif").string();
  ASSERT_EQ(sh("gdal_translate -q -b 1 -b 2 -b 3 -mask 4 -co COMPRESS=JPEG -co PHOTOMETRIC=YCBCR " + four + " " +
               masked).code, 0);
  ASSERT_EQ(sh("gdal_translate -q -of COG -co COMPRESS=JPEG -co OVERVIEW_RESAMPLING=AVERAGE " + masked + " " + cog).code, 0);
  for (const std::string& f : {masked, cog}) {
    const io::GeoRaster h = io::read_georaster(f, false);
    EXPECT_TRUE(h.mask_band) << f;
    EXPECT_EQ(h.alpha_band, 4) << f;
    const Result info = run("info " + f);
    EXPECT_NE(info.out.find("raster 500x500, 3 band(s) and a mask"), std::string::npos) << info.out;
    EXPECT_EQ(valid(f), all - quarter) << f;
    // Read at half size: the masked quarter and the column that straddles its edge have no imagery.
    recon::TileOptions o;
    o.tile = f;
    o.dsm = dsm;
    o.max_side = std::max(t.width, t.height) / 2;
    const recon::GeoReference half = recon::load_tile_reference(o, geo::EarthModel::sphere());
    int left = 0, right = 0;
    for (int v = 0; v < half.valid.rows; ++v) {
      for (int u = 0; u < half.valid.cols; ++u) (u < t.width / 8 ? left : right) += half.valid(v, u);
    }
    EXPECT_EQ(left, 0) << f;
    EXPECT_GT(right, 0) << f;
  }
  EXPECT_FALSE(io::read_georaster(rgba, false).mask_band);  // an alpha band is not a mask of its own
  EXPECT_FALSE(io::read_georaster(rgbn, false).mask_band);
  // A DSM's internal mask leaves its masked heights out, on the tile's grid and warped from another CRS.
  io::GeoRaster h = io::read_georaster(dsm);
  cv::Mat keep;
  fourth.convertTo(keep, h.bands[0].depth());
  h.bands.push_back(keep);
  h.band_names.push_back("");
  const std::string two = (scratch() / "dsm_two.tif").string(), two_3857 = (scratch() / "dsm_two_3857.tif").string();
  io::write_geotiff(two, h);
  ASSERT_EQ(sh("gdalwarp -q -overwrite -r near -t_srs EPSG:3857 " + two + " " + two_3857).code, 0);
  for (const std::string& f : {two, two_3857}) {
    const std::string m = f.substr(0, f.size() - 4) + "_masked.tif";
    ASSERT_EQ(sh("gdal_translate -q -b 1 -mask 2 " + f + " " + m).code, 0);
    recon::TileOptions o;
    o.tile = (ref_dir(d) / "tile.tif").string();
    o.dsm = m;
    size_t n = 0;
    for (const uint8_t v : recon::load_tile_reference(o, geo::EarthModel::sphere()).valid.data) n += v;
    EXPECT_NEAR(double(n), double(all - quarter), f == two ? 0.0 : 0.02 * double(all)) << m;
  }
  // Nodata 0 in the three colour bands of a black square: those pixels are invalid.
  io::GeoRaster nd = io::read_georaster((ref_dir(d) / "tile.tif").string());
  for (auto& b : nd.bands) b(cv::Rect(10, 10, 20, 20)).setTo(0);
  nd.nodata = 0;
  const std::string with_nodata = (scratch() / "nodata.tif").string();
  io::write_geotiff(with_nodata, nd);
  EXPECT_EQ(valid(with_nodata), all - 400);
}

// A five-band multispectral mosaic (blue, green, red, red edge, near infrared): its red, green and
// blue are found by GDAL's colour interpretation, else by the bands' names, and the tile looks as
// its RGB twin does; with neither, bands 1-3 are taken and register says so.
TEST(RealReferences, AMultispectralTilesColoursAreFoundByInterpretationOrName) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  const std::string rgb = (ref_dir(d) / "tile.tif").string(), dsm = (ref_dir(d) / "dsm.tif").string();
  io::GeoRaster t = io::read_georaster(rgb);
  ASSERT_EQ(t.bands.size(), 3u);
  io::GeoRaster ms = t;
  ms.bands = {t.bands[2], t.bands[1], t.bands[0], t.bands[0] / 2, t.bands[1] / 2};
  ms.band_names = {"Blue", "Green", "Red", "Red edge", "NIR"};
  const std::string named = (scratch() / "ms_named.tif").string(), plain = (scratch() / "ms_plain.tif").string(),
                    interp = (scratch() / "ms_interp.tif").string();
  io::write_geotiff(named, ms);
  ms.band_names.assign(5, "");
  io::write_geotiff(plain, ms);
  ASSERT_EQ(sh("gdal_translate -q -colorinterp blue,green,red,undefined,undefined " + plain + " " + interp).code, 0);
  EXPECT_EQ(io::read_georaster(rgb, false).rgb_bands, (std::array<int, 3>{0, 1, 2}));
  const auto bgr = [&](const std::string& tile) {
    recon::TileOptions o;
    o.tile = tile;
    o.dsm = dsm;
    return recon::load_tile_reference(o, geo::EarthModel::sphere()).bgr;
  };
  const cv::Mat want = bgr(rgb);
  for (const auto& [f, from] : {std::pair<std::string, std::string>{named, "band names"}, {interp, "colour interpretation"}}) {
    const io::GeoRaster h = io::read_georaster(f, false);
    EXPECT_EQ(h.rgb_bands, (std::array<int, 3>{2, 1, 0})) << f;
    EXPECT_EQ(h.rgb_from, from) << f;
    EXPECT_EQ(cv::norm(bgr(f), want, cv::NORM_INF), 0.0) << f;
  }
  EXPECT_EQ(io::read_georaster(plain, false).rgb_from, "first three");
  EXPECT_GT(cv::norm(bgr(plain), want, cv::NORM_INF), 0.0);
  const Result r = run("register --query " + query_png(d) + " --reference " + plain + " --dem " + dsm +
                       " --method homography --out " + (scratch() / "ms_out").string());
  EXPECT_NE(r.err.find("has 5 bands and says not which are red, green and blue"), std::string::npos) << r.err;
  EXPECT_NE(run("info " + named).out.find("colour: bands 3, 2, 1 as red, green, blue (by their names)"), std::string::npos);
}

namespace {
recon::GeoReference load(const std::string& tile, const std::string& dsm) {
  recon::TileOptions o;
  o.tile = tile;
  o.dsm = dsm;
  return recon::load_tile_reference(o, geo::EarthModel::sphere());
}
double max_alt_difference(const recon::GeoReference& a, const recon::GeoReference& b) {
  double worst = 0;
  for (size_t i = 0; i < a.geodetic.alt.size(); ++i) {
    const double x = a.geodetic.alt.data[i], y = b.geodetic.alt.data[i];
    if (std::isfinite(x) != std::isfinite(y)) return INFINITY;
    if (std::isfinite(x)) worst = std::max(worst, std::abs(x - y));
  }
  return worst;
}
}  // namespace

// Files that store something else than what they mean, each read as what it means: a DSM of Int16
// centimetres with a scale and offset (on the tile's grid, and warped from another CRS), a DSM
// whose Float32 nodata is not a double, an orthophoto of colour-table indices, grids that are a
// mirror image of the ground, a float tile with NaN nodata, a tile inside a tar archive; and a
// raster placed only by ground control points, refused with what to do.
TEST(RealReferences, StoredNumbersColourTablesAndMirroredGridsAreReadAsWhatTheyMean) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const fs::path d = scene(kUtm);
  const fs::path r = ref_dir(d);
  const std::string tile = (r / "tile.tif").string(), dsm = (r / "dsm.tif").string();
  const recon::GeoReference plain = load(tile, dsm);
  // Heights as Int16 centimetres above 100 m: value = stored * 0.01 + 100.
  const std::string i16 = (scratch() / "dsm_i16.tif").string();
  ASSERT_EQ(sh("gdal_translate -q -ot Int16 -scale 100 400 0 30000 -a_scale 0.01 -a_offset 100 " + dsm + " " + i16).code, 0);
  EXPECT_LE(max_alt_difference(load(tile, i16), plain), 0.006);  // half a centimetre of rounding
  const std::string dsm4326 = (scratch() / "dsm_4326.tif").string(), i16_4326 = (scratch() / "dsm_4326_i16.tif").string();
  ASSERT_EQ(sh("gdalwarp -q -overwrite -t_srs EPSG:4326 -r bilinear " + dsm + " " + dsm4326).code, 0);
  ASSERT_EQ(sh("gdal_translate -q -ot Int16 -scale 100 400 0 30000 -a_scale 0.01 -a_offset 100 " + dsm4326 + " " +
               i16_4326).code, 0);
  EXPECT_LE(max_alt_difference(load(tile, i16_4326), load(tile, dsm4326)), 0.006);
  // Float32 heights with a hole of -9999.9, declared as nodata by a VRT (the double -9999.9 is not
  // the float the band holds).
  io::GeoRaster holed = io::read_georaster(dsm);
  ASSERT_EQ(holed.bands[0].depth(), CV_32F);
  holed.bands[0](cv::Rect(40, 40, 30, 30)).setTo(-9999.9f);
  const std::string holed_tif = (scratch() / "dsm_holed.tif").string(), holed_vrt = (scratch() / "dsm_holed.vrt").string();
  io::write_geotiff(holed_tif, holed);
  ASSERT_EQ(sh("gdal_translate -q -of VRT -a_nodata -9999.9 " + holed_tif + " " + holed_vrt).code, 0);
  const recon::GeoReference h = load(tile, holed_vrt);
  EXPECT_EQ(h.surface.uncovered_pixels, 900u);
  EXPECT_FALSE(h.valid(50, 50));
  // A grey orthophoto stored as colour-table indices, with a table that maps index k to grey 255 - k.
  const std::string grey = (scratch() / "grey.tif").string(), pal_vrt = (scratch() / "pal.vrt").string(),
                    pal = (scratch() / "pal.tif").string();
  ASSERT_EQ(sh("gdal_translate -q -b 1 " + tile + " " + grey).code, 0);
  ASSERT_EQ(sh("gdal_translate -q -of VRT " + grey + " " + pal_vrt).code, 0);
  {
    std::string vrt = read_text_file(pal_vrt);
    std::string table = "<ColorInterp>Palette</ColorInterp><ColorTable>";
    for (int k = 0; k < 256; ++k) {
      const std::string c = std::to_string(255 - k);
      table += "<Entry c1=\"" + c + "\" c2=\"" + c + "\" c3=\"" + c + "\" c4=\"255\"/>";
    }
    table += "</ColorTable>";
    const size_t at = vrt.find("<ColorInterp>"), end = vrt.find("</ColorInterp>");
    ASSERT_TRUE(at != std::string::npos && end != std::string::npos) << vrt;
    vrt.replace(at, end + std::string("</ColorInterp>").size() - at, table);
    std::ofstream(pal_vrt) << vrt;
  }
  ASSERT_EQ(sh("gdal_translate -q " + pal_vrt + " " + pal).code, 0);
  {
    const io::GeoRaster g = io::read_georaster(grey), p = io::read_georaster(pal);
    ASSERT_TRUE(p.palette);
    ASSERT_EQ(p.bands.size(), 4u);  // red, green, blue, alpha
    cv::Mat want = 255 - g.bands[0];
    for (int c = 0; c < 3; ++c) EXPECT_EQ(cv::norm(p.bands[size_t(c)], want, cv::NORM_INF), 0.0) << c;
    EXPECT_EQ(p.alpha_band, 4);
    EXPECT_EQ(cv::countNonZero(p.bands[3] != 255), 0);
  }
  // With an index as nodata (as a paletted mosaic's collar has): its pixels are transparent, not its colour.
  {
    const io::GeoRaster g = io::read_georaster(grey);
    const int index = g.bands[0].at<uint8_t>(g.height / 2, g.width / 2);
    const std::string pal_nd = (scratch() / "pal_nodata.tif").string();
    ASSERT_EQ(sh("gdal_translate -q -a_nodata " + std::to_string(index) + " " + pal + " " + pal_nd).code, 0);
    const io::GeoRaster p = io::read_georaster(pal_nd);
    EXPECT_FALSE(p.nodata.has_value());
    EXPECT_EQ(cv::countNonZero(p.bands[3] == 0), cv::countNonZero(g.bands[0] == index));
    EXPECT_EQ(p.bands[3].at<uint8_t>(g.height / 2, g.width / 2), 0);
  }
  // With a mask of its own (the left quarter masked): those pixels are transparent too.
  {
    const std::string two = (scratch() / "pal_and_mask.vrt").string(), masked = (scratch() / "pal_masked.tif").string();
    const io::GeoRaster g = io::read_georaster(grey);
    io::GeoRaster m = g;
    m.bands[0] = cv::Mat(g.height, g.width, CV_8U, cv::Scalar(255));
    m.bands[0](cv::Rect(0, 0, g.width / 4, g.height)).setTo(0);
    const std::string mask_tif = (scratch() / "pal_mask_values.tif").string();
    io::write_geotiff(mask_tif, m);
    std::string vrt = read_text_file(pal_vrt);  // the colour table's VRT with the mask's values as band 2
    const size_t end = vrt.rfind("</VRTDataset>");
    ASSERT_NE(end, std::string::npos);
    vrt.insert(end, "<VRTRasterBand dataType=\"Byte\" band=\"2\"><SimpleSource><SourceFilename relativeToVRT=\"0\">" +
                        mask_tif + "</SourceFilename><SourceBand>1</SourceBand></SimpleSource></VRTRasterBand>");
    std::ofstream(two) << vrt;
    ASSERT_EQ(sh("gdal_translate -q -b 1 -mask 2 " + two + " " + masked).code, 0);
    const io::GeoRaster p = io::read_georaster(masked);
    ASSERT_TRUE(p.palette && p.mask_band);
    ASSERT_EQ(p.bands.size(), 4u);
    EXPECT_EQ(cv::countNonZero(p.bands[3] == 0), (g.width / 4) * g.height);
  }
  expect_one_error_line(run("register --query " + query_png(d) + " --reference " + tile + " --dem " + pal +
                            " --method homography --out " + (scratch() / "pal_dsm").string()),
                        "is a colour-table image, not heights");
  // Mirror images of the ground: rows south to north, and columns west to east reversed, with the DSM
  // mirrored alike (read on the tile's grid). Read mirrored back, they are the tile itself, on its
  // own grid, whole and in a window around a prior.
  const auto mirror = [&](const std::string& path, int flip, const std::string& to) {
    io::GeoRaster m = io::read_georaster(path);
    auto& g = m.geotransform;
    if (flip == 0)
      g = {g[0] + m.height * g[2], g[1], -g[2], g[3] + m.height * g[5], g[4], -g[5]};
    else
      g = {g[0] + m.width * g[1], -g[1], g[2], g[3] + m.width * g[4], -g[4], g[5]};
    for (auto& b : m.bands) cv::flip(b, b, flip);
    io::write_geotiff(to, m);
  };
  for (const int flip : {0, 1}) {
    const std::string mt = (scratch() / ("mirrored_" + std::to_string(flip) + ".tif")).string(),
                      md = (scratch() / ("mirrored_dsm_" + std::to_string(flip) + ".tif")).string();
    mirror(tile, flip, mt);
    mirror(dsm, flip, md);
    const recon::GeoReference got = load(mt, md);
    EXPECT_EQ(got.tile_read->mirrored, flip == 0 ? "rows" : "columns");
    EXPECT_FALSE(got.surface.warped);
    EXPECT_EQ(cv::norm(got.bgr, plain.bgr, cv::NORM_INF), 0.0) << flip;
    for (int k = 0; k < 6; ++k)
      EXPECT_NEAR(got.grid->geotransform[size_t(k)], plain.grid->geotransform[size_t(k)],
                  1e-9 * (1 + std::abs(plain.grid->geotransform[size_t(k)])));
    EXPECT_LE(max_alt_difference(got, plain), 1e-9);
    // A window: the plain tile's pixels at the same place.
    recon::TileOptions o;
    o.tile = mt;
    o.dsm = md;
    o.window = recon::GeoWindow{plain.geodetic.lat(200, 220), plain.geodetic.lon(200, 220), 60};
    const recon::GeoReference w = recon::load_tile_reference(o, geo::EarthModel::sphere());
    ASSERT_TRUE(w.tile_read->windowed());
    const cv::Point2d c = w.grid->pixel_center_to_crs(0, 0), at = plain.grid->crs_to_pixel_center(c.x, c.y);
    const int ox = int(std::lround(at.x)), oy = int(std::lround(at.y));
    EXPECT_NEAR(at.x, ox, 1e-6);
    EXPECT_NEAR(at.y, oy, 1e-6);
    ASSERT_TRUE(ox >= 0 && oy >= 0 && ox + w.width() <= plain.width() && oy + w.height() <= plain.height());
    EXPECT_EQ(cv::norm(w.bgr, plain.bgr(cv::Rect(ox, oy, w.width(), w.height())), cv::NORM_INF), 0.0) << flip;
    double worst = 0;
    for (int v = 0; v < w.height(); ++v)
      for (int u = 0; u < w.width(); ++u)
        if (std::isfinite(w.geodetic.alt(v, u)))
          worst = std::max(worst, std::abs(w.geodetic.alt(v, u) - plain.geodetic.alt(oy + v, ox + u)));
    EXPECT_LE(worst, 1e-6) << flip;  // the same heights, through ECEF and back
  }
  // A Float32 orthophoto whose nodata is NaN: its NaN pixels have no imagery.
  io::GeoRaster f = io::read_georaster(tile);
  for (auto& b : f.bands) {
    b.convertTo(b, CV_32F, 1 / 255.0);
    b(cv::Rect(f.width / 2, f.height / 2, 25, 20)).setTo(std::nanf(""));  // amid the imagery
  }
  f.nodata = std::nan("");
  const std::string float_tile = (scratch() / "float_nan.tif").string();
  io::write_geotiff(float_tile, f);
  size_t lost = 0;
  const recon::GeoReference fr = load(float_tile, dsm);
  for (size_t i = 0; i < fr.valid.size(); ++i) lost += plain.valid.data[i] && !fr.valid.data[i];
  EXPECT_EQ(lost, 500u);
  // A tile inside a tar archive, through GDAL's /vsitar/.
  ASSERT_EQ(sh("tar -C " + r.string() + " -cf " + (scratch() / "tiles.tar").string() + " tile.tif").code, 0);
  EXPECT_EQ(cv::norm(load("/vsitar/" + (scratch() / "tiles.tar").string() + "/tile.tif", dsm).bgr, plain.bgr,
                     cv::NORM_INF), 0.0);
  // Placed by ground control points only (a photo with three GCPs).
  const std::string gcp = (scratch() / "gcp.tif").string();
  ASSERT_EQ(sh("gdal_translate -q -a_srs EPSG:4326 -gcp 0 0 -87.6 41.9 -gcp 100 0 -87.5 41.9 -gcp 0 100 -87.6 41.8 " +
               query_png(d) + " " + gcp).code, 0);
  ASSERT_EQ(io::read_georaster(gcp, false).gcp_count, 3);
  ASSERT_FALSE(io::read_georaster(gcp, false).has_geotransform);
  expect_one_error_line(run("register --query " + query_png(d) + " --reference " + gcp + " --method homography --out " +
                            (scratch() / "gcp_out").string()),
                        "ground control points, not by a geotransform: orthorectify it");
}

// GPS and focal as cameras and exporters write them, each read as what it means: unsigned rationals
// past 2^31, a rounded 60 seconds, 0/0 in an unused seconds field, lower-case N/S/E/W, the 0, 0 a
// camera writes before its fix, GPS only in XMP (a Lightroom export), and a resized copy whose
// exporter updated the EXIF size beside the camera's calibrated focal; Skydio's own XMP.
TEST(RealReferences, GpsAndFocalAsCamerasAndExportersWriteThemAreReadAsTheyMean) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const auto [d, c, img, f35] = utm_photo();
  const std::string base = (scratch() / "gps_base.jpg").string();
  io::write_image(base, img);
  write_exif(base, c, f35, c.heading_deg);
  erase_metadata(base, {"Xmp.drone-dji.GpsLatitude", "Xmp.drone-dji.GpsLongitude"});  // EXIF's position alone
  const auto variant = [&](const std::string& name, const std::function<void(const std::string&)>& edit) {
    const std::string f = (scratch() / name).string();
    fs::copy_file(base, f, fs::copy_options::overwrite_existing);
    edit(f);
    return io::read_drone_metadata(f);
  };
  const auto big_dms = [](double a) {  // degrees, minutes, and seconds as a numerator of about 4e9 (over 2^31)
    a = std::abs(a);
    const long deg = long(a), min = long((a - double(deg)) * 60);
    const double sec = ((a - double(deg)) * 60 - double(min)) * 60;
    const long long den = std::llround(4.0e9 / std::max(sec, 1.0));
    Exiv2::URationalValue v;
    v.read(std::to_string(deg) + "/1 " + std::to_string(min) + "/1 " + std::to_string(std::llround(sec * double(den))) +
           "/" + std::to_string(den));
    return v;
  };
  {  // seconds of about 4e9 / 1e8, an altitude of 3232400000 / 2e7
    const io::DroneMetadata m = variant("big.jpg", [&](const std::string& f) {
      set_exif(f, "Exif.GPSInfo.GPSLatitude", big_dms(c.lat));
      set_exif(f, "Exif.GPSInfo.GPSAltitude", Exiv2::URational(3232400000u, 20000000u));
    });
    ASSERT_TRUE(m.lat_deg) << m.problems_text();
    EXPECT_NEAR(*m.lat_deg, c.lat, 1e-8);
    EXPECT_NEAR(*m.gps_alt_m, 161.62, 1e-9);
  }
  {  // 41 deg 59' 60.00" is 42 deg; 0/0 seconds after decimal minutes; a lower-case reference
    const io::DroneMetadata m = variant("lenient.jpg", [&](const std::string& f) {
      Exiv2::URationalValue lat, lon;
      lat.read("41/1 59/1 6000/100");
      const double a = std::abs(c.lon), minutes = (a - std::floor(a)) * 60;
      lon.read(std::to_string(long(a)) + "/1 " + std::to_string(std::llround(minutes * 1e6)) + "/1000000 0/0");
      set_exif(f, "Exif.GPSInfo.GPSLatitude", lat);
      set_exif(f, "Exif.GPSInfo.GPSLongitude", lon);
      set_exif(f, "Exif.GPSInfo.GPSLongitudeRef", std::string(c.lon < 0 ? "w" : "e"));
    });
    ASSERT_TRUE(m.lat_deg) << m.problems_text();
    EXPECT_NEAR(*m.lat_deg, 42.0, 1e-12);
    EXPECT_NEAR(*m.lon_deg, c.lon, 1e-8);
  }
  {  // before the fix: 0, 0 is no place to look
    const io::DroneMetadata m = variant("zero.jpg", [&](const std::string& f) {
      Exiv2::URationalValue z;
      z.read("0/1 0/1 0/1");
      set_exif(f, "Exif.GPSInfo.GPSLatitude", z);
      set_exif(f, "Exif.GPSInfo.GPSLongitude", z);
    });
    EXPECT_FALSE(m.lat_deg);
    ASSERT_EQ(m.problems.size(), 1u);
    EXPECT_NE(m.problems[0].find("0, 0"), std::string::npos) << m.problems[0];
  }
  {  // XMP only: EXIF's GPS and 35 mm focal gone, XMP's exif: properties as Lightroom writes them
    const io::DroneMetadata m = variant("xmp_gps.jpg", [&](const std::string& f) {
      erase_metadata(f, {"Exif.GPSInfo.GPSLatitude", "Exif.GPSInfo.GPSLatitudeRef", "Exif.GPSInfo.GPSLongitude",
                         "Exif.GPSInfo.GPSLongitudeRef", "Exif.Photo.FocalLengthIn35mmFilm"});
      char lat[64], lon[64];
      std::snprintf(lat, sizeof lat, "%d,%.6f%c", int(std::abs(c.lat)), (std::abs(c.lat) - int(std::abs(c.lat))) * 60,
                    c.lat < 0 ? 'S' : 'N');
      std::snprintf(lon, sizeof lon, "%d,%.6f%c", int(std::abs(c.lon)), (std::abs(c.lon) - int(std::abs(c.lon))) * 60,
                    c.lon < 0 ? 'W' : 'E');
      set_xmp(f, "Xmp.exif.GPSLatitude", lat);
      set_xmp(f, "Xmp.exif.GPSLongitude", lon);
      set_xmp(f, "Xmp.exif.FocalLengthIn35mmFilm", std::to_string(std::lround(f35)));
    });
    ASSERT_TRUE(m.lat_deg) << m.problems_text();
    EXPECT_EQ(m.position_from, "XMP exif:GPS");
    EXPECT_NEAR(*m.lat_deg, c.lat, 1e-7);  // 1e-6 minutes
    EXPECT_NEAR(*m.lon_deg, c.lon, 1e-7);
    ASSERT_TRUE(m.focal_35mm);
    EXPECT_EQ(*m.focal_35mm, double(std::lround(f35)));
  }
  {  // EXIF's latitude without a longitude, XMP's longitude: one position is not made of two
    const io::DroneMetadata m = variant("half_and_half.jpg", [&](const std::string& f) {
      erase_metadata(f, {"Exif.GPSInfo.GPSLongitude", "Exif.GPSInfo.GPSLongitudeRef"});
      set_xmp(f, "Xmp.exif.GPSLongitude", "8,30.5W");
    });
    EXPECT_FALSE(m.lat_deg);
    ASSERT_EQ(m.problems.size(), 1u);
    EXPECT_NE(m.problems[0].find("a latitude without a longitude"), std::string::npos) << m.problems[0];
  }
  {  // a void fix and no position at all: nothing unusable to report
    const io::DroneMetadata m = variant("void_no_gps.jpg", [&](const std::string& f) {
      erase_metadata(f, {"Exif.GPSInfo.GPSLatitude", "Exif.GPSInfo.GPSLatitudeRef", "Exif.GPSInfo.GPSLongitude",
                         "Exif.GPSInfo.GPSLongitudeRef"});
      set_exif(f, "Exif.GPSInfo.GPSStatus", std::string("V"));
    });
    EXPECT_FALSE(m.lat_deg);
    EXPECT_TRUE(m.problems.empty()) << m.problems_text();
  }
  {  // resized to this size from 2x, the EXIF size updated, the calibrated focal the camera's
    const io::DroneMetadata m = variant("resized_updated.jpg", [&](const std::string& f) {
      set_exif(f, "Exif.Photo.PixelXDimension", uint32_t(img.cols));
      set_exif(f, "Exif.Photo.PixelYDimension", uint32_t(img.rows));
      set_xmp(f, "Xmp.drone-dji.CalibratedFocalLength", std::to_string(2 * c.focal_px));
    });
    std::string how;
    EXPECT_NEAR(*m.focal_px(img.cols, img.rows, &how), c.focal_px, 0.02 * c.focal_px) << how;
    EXPECT_NE(how.find("resized"), std::string::npos) << how;
  }
  {  // Skydio: its own XMP namespace, the camera's orientation in a structure
    const std::string f = (scratch() / "skydio.jpg").string();
    io::write_image(f, img);
    char packet[1200];
    std::snprintf(packet, sizeof packet,
                  "<x:xmpmeta xmlns:x=\"adobe:ns:meta/\"><rdf:RDF xmlns:rdf=\"http://www.w3.org/1999/02/22-rdf-syntax-ns#\">"
                  "<rdf:Description rdf:about=\"\" xmlns:drone-skydio=\"https://www.skydio.com/drone-skydio/1.0/\" "
                  "drone-skydio:Latitude=\"%.9f\" drone-skydio:Longitude=\"%.9f\" drone-skydio:AbsoluteAltitude=\"161.62\">"
                  "<drone-skydio:CameraOrientationNED rdf:parseType=\"Resource\"><drone-skydio:Yaw>%.2f</drone-skydio:Yaw>"
                  "<drone-skydio:Pitch>-45.00</drone-skydio:Pitch><drone-skydio:Roll>0.00</drone-skydio:Roll>"
                  "</drone-skydio:CameraOrientationNED></rdf:Description></rdf:RDF></x:xmpmeta>",
                  c.lat, c.lon, c.heading_deg);
    auto image = Exiv2::ImageFactory::open(f);
    ASSERT_TRUE(image.get() != nullptr);
    image->setXmpPacket(packet);
    image->writeXmpFromPacket(true);
    image->writeMetadata();
    const io::DroneMetadata m = io::read_drone_metadata(f);
    ASSERT_TRUE(m.lat_deg) << m.problems_text();
    EXPECT_EQ(m.position_from, "XMP drone-skydio");
    EXPECT_NEAR(*m.lat_deg, c.lat, 1e-9);
    EXPECT_NEAR(*m.lon_deg, c.lon, 1e-9);
    ASSERT_TRUE(m.heading_deg());
    EXPECT_NEAR(*m.heading_deg(), c.heading_deg, 0.006);
    EXPECT_NEAR(*m.gimbal_pitch_deg, -45.0, 1e-12);
    EXPECT_NEAR(*m.absolute_alt_m, 161.62, 1e-12);
    // Before a fix, 0, 0: not used, and said (as for DJI's XMP and EXIF).
    std::string unfixed = packet;
    for (const std::string key : {"Latitude=\"", "Longitude=\""}) {
      const size_t at = unfixed.find("drone-skydio:" + key) + key.size() + 13;
      unfixed.replace(at, unfixed.find('"', at) - at, "0.000000000");
    }
    image->setXmpPacket(unfixed);
    image->writeXmpFromPacket(true);
    image->writeMetadata();
    const io::DroneMetadata z = io::read_drone_metadata(f);
    EXPECT_FALSE(z.lat_deg);
    EXPECT_NE(z.problems_text().find("XMP drone-skydio GPS is 0, 0"), std::string::npos) << z.problems_text();
  }
  // The same EXIF size with the calibrated focal of these pixels: that one is used, as it is exact.
  const io::DroneMetadata same = variant("calibrated.jpg", [&](const std::string& f) {
    set_exif(f, "Exif.Photo.PixelXDimension", uint32_t(img.cols));
    set_exif(f, "Exif.Photo.PixelYDimension", uint32_t(img.rows));
    set_xmp(f, "Xmp.drone-dji.CalibratedFocalLength", std::to_string(c.focal_px));
  });
  std::string how;
  EXPECT_NEAR(*same.focal_px(img.cols, img.rows, &how), c.focal_px, 1e-3) << how;
  EXPECT_EQ(how, "calibrated focal length (XMP)");
}

// Photos as they reach users after the camera: turned to portrait by a viewer (the EXIF size is
// still the camera's), resized without their EXIF size, with a void GPS fix, with an EXIF
// Orientation, a 12-bit TIFF with a 16-bit alpha band, a JPEG cut short. Each gives its true focal
// or says what it cannot give.
TEST(RealReferences, PhotosTurnedResizedOrCutShortGiveTheirTrueValuesOrSaySo) {
  if (!have_gdal_tools()) GTEST_SKIP() << "needs gdal-bin and proj-bin";
  const auto [d, c, img, f35] = utm_photo();
  const std::string tile = (ref_dir(d) / "tile.tif").string(), dsm = (ref_dir(d) / "dsm.tif").string();
  // Taken at 10x this size (the EXIF size and the calibrated focal are the camera's), then turned to
  // portrait: the focal of these pixels is the true one, by the long sides.
  cv::Mat portrait;
  cv::rotate(img, portrait, cv::ROTATE_90_CLOCKWISE);
  const std::string turned = (scratch() / "turned.jpg").string();
  io::write_image(turned, portrait);
  write_exif(turned, c, f35, c.heading_deg);
  set_exif(turned, "Exif.Photo.PixelXDimension", uint32_t(10 * img.cols));
  set_exif(turned, "Exif.Photo.PixelYDimension", uint32_t(10 * img.rows));
  set_xmp(turned, "Xmp.drone-dji.CalibratedFocalLength", std::to_string(10 * c.focal_px));
  {
    const io::DroneMetadata m = io::read_drone_metadata(turned);
    std::string how;
    EXPECT_TRUE(m.turned_against_exif_size(portrait.cols, portrait.rows));
    EXPECT_NEAR(*m.focal_px(portrait.cols, portrait.rows, &how), c.focal_px, 1e-3) << how;
    EXPECT_NE(how.find("long sides"), std::string::npos) << how;
  }
  // Registered as it was taken (turned back; which way no tag says: a camera found upside down says
  // it was the other), so the camera search has no roll to face and the yaw is its heading; the
  // outputs are on the pixels as stored, and right there.
  for (const auto& [turn, first] : {std::pair{cv::ROTATE_90_CLOCKWISE, false}, std::pair{cv::ROTATE_90_COUNTERCLOCKWISE, true}}) {
    cv::Mat stored;
    cv::rotate(img, stored, turn);
    const std::string photo = (scratch() / (first ? "turned_ccw.jpg" : "turned_cw.jpg")).string();
    io::write_image(photo, stored);
    write_exif(photo, c, f35, c.heading_deg);
    set_exif(photo, "Exif.Photo.PixelXDimension", uint32_t(img.cols));  // the camera's landscape size
    set_exif(photo, "Exif.Photo.PixelYDimension", uint32_t(img.rows));
    const fs::path out = scratch() / (first ? "turned_ccw_out" : "turned_cw_out");
    const Result t = run("register --query " + photo + " --reference " + tile + " --dem " + dsm +
                         " --method pnp-dem --heading exif --focal exif --out " + out.string());
    ASSERT_EQ(t.code, 0) << t.err;
    const nlohmann::json s = io::read_json((out / "summary.json").string());
    EXPECT_NE(s.value("registered_unturned", "").find(first ? "(90 deg clockwise)" : "(90 deg counter-clockwise)"),
              std::string::npos) << s.value("registered_unturned", "");
    EXPECT_EQ(s["registered_unturned_deg"].get<int>(), first ? 90 : -90);
    EXPECT_EQ(s["registered_unturned_from"], "gravity");  // an oblique view: its yaw stays a check
    EXPECT_LT(std::abs(s["metadata_check"]["heading_difference_deg"].get<double>()), 5.0) << s.dump();
    cv::Mat truth_lat, pred_lat;
    const io::LatLonMap truth = io::read_ground_truth_npz(query_npz(d), geo::EarthModel::sphere());
    const io::LatLonMap pred = io::read_prediction((out / "latlon.npz").string());
    ASSERT_EQ(pred.cols(), stored.cols);
    ASSERT_EQ(pred.rows(), stored.rows);
    // The truth turned as the photo was: the pixel-wise error on the stored grid.
    cv::Mat lat(truth.rows(), truth.cols(), CV_64F, const_cast<double*>(truth.lat.data.data()));
    cv::Mat lon(truth.rows(), truth.cols(), CV_64F, const_cast<double*>(truth.lon.data.data()));
    cv::Mat ok(truth.rows(), truth.cols(), CV_8U, const_cast<uint8_t*>(truth.valid.data.data()));
    cv::Mat tlat, tlon, tok;
    cv::rotate(lat, tlat, turn);
    cv::rotate(lon, tlon, turn);
    cv::rotate(ok, tok, turn);
    std::vector<double> errors;
    for (int v = 0; v < stored.rows; ++v)
      for (int u = 0; u < stored.cols; ++u)
        if (tok.at<uint8_t>(v, u) && pred.valid(v, u))
          errors.push_back(geo::haversine_m(tlat.at<double>(v, u), tlon.at<double>(v, u), pred.lat(v, u), pred.lon(v, u)));
    ASSERT_GT(errors.size(), size_t(stored.total() / 2));
    std::nth_element(errors.begin(), errors.begin() + long(errors.size() / 2), errors.end());
    EXPECT_LT(errors[errors.size() / 2], 1.0) << (first ? "counter-clockwise" : "clockwise");
  }
  // The tries of a turned photo share one --budget-s: with a yaw 90 deg off no try finds its camera,
  // and those after the budget is spent are not run (each had taken the whole budget again).
  {
    cv::Mat stored;
    cv::rotate(img, stored, cv::ROTATE_90_CLOCKWISE);
    const std::string photo = (scratch() / "turned_budget.jpg").string();
    io::write_image(photo, stored);
    write_exif(photo, c, f35, std::fmod(c.heading_deg + 90, 360));
    set_exif(photo, "Exif.Photo.PixelXDimension", uint32_t(img.cols));
    set_exif(photo, "Exif.Photo.PixelYDimension", uint32_t(img.rows));
    const fs::path out = scratch() / "turned_budget_out";
    const Result t = run("register --query " + photo + " --reference " + tile + " --dem " + dsm +
                         " --method pnp-dem --heading exif --focal exif --budget-s 1 --out " + out.string());
    EXPECT_EQ(t.code, 1) << t.err;
    EXPECT_NE(t.err.find("no time left of --budget-s 1 s"), std::string::npos) << t.err;
    const nlohmann::json s = io::read_json((out / "summary.json").string());
    EXPECT_GE(s["timings"]["total_s"].get<double>(), s["timings"]["this_try_s"].get<double>());
    EXPECT_LT(s["timings"]["total_s"].get<double>(), s["timings"]["this_try_s"].get<double>() + 2.5) << s["timings"].dump();
  }
  // Resized to this size without an EXIF size: FocalLength x FocalPlaneXResolution is the full
  // camera's (10x), the 35 mm equivalent is not, and it is the one used.
  const std::string resized = (scratch() / "resized.jpg").string();
  io::write_image(resized, img);
  write_exif(resized, c, f35, c.heading_deg);
  set_exif(resized, "Exif.Photo.FocalPlaneXResolution", Exiv2::URational(int(std::lround(10 * c.focal_px / 8.8 * 1000)), 1000));
  set_exif(resized, "Exif.Photo.FocalPlaneResolutionUnit", uint16_t(4));  // per mm
  {
    const io::DroneMetadata m = io::read_drone_metadata(resized);
    std::string how;
    EXPECT_NEAR(*m.focal_px(img.cols, img.rows, &how), c.focal_px, 0.02 * c.focal_px) << how;
    EXPECT_NE(how.find("resized"), std::string::npos) << how;
  }
  // A void fix (GPSStatus V): its EXIF position is not used, and info says why.
  const std::string void_fix = (scratch() / "void_fix.jpg").string();
  io::write_image(void_fix, img);
  write_exif(void_fix, c, f35, c.heading_deg);
  set_exif(void_fix, "Exif.GPSInfo.GPSStatus", std::string("V"));
  {
    const io::DroneMetadata m = io::read_drone_metadata(void_fix);
    EXPECT_EQ(m.position_from, "XMP drone-dji");  // the XMP position stands
    ASSERT_EQ(m.problems.size(), 1u);
    EXPECT_NE(m.problems[0].find("no fix"), std::string::npos);
  }
  // EXIF Orientation 6: registered as stored, and said on stderr and in summary.json.
  const std::string oriented = (scratch() / "oriented.jpg").string();
  io::write_image(oriented, img);
  write_exif(oriented, c, f35, c.heading_deg);
  set_exif(oriented, "Exif.Image.Orientation", uint16_t(6));
  const fs::path oriented_out = scratch() / "oriented_out";
  const Result o = run("register --query " + oriented + " --reference " + tile + " --method homography --out " +
                       oriented_out.string());
  ASSERT_EQ(o.code, 0) << o.err;
  EXPECT_NE(o.err.find("EXIF Orientation 6"), std::string::npos) << o.err;
  EXPECT_EQ(io::read_json((oriented_out / "summary.json").string())["query_exif_orientation"], 6);
  // 12-bit colours with a 16-bit alpha band: scaled by the colours' range, not the alpha's.
  io::GeoRaster rgba;
  rgba.width = img.cols;
  rgba.height = img.rows;
  std::vector<cv::Mat> ch;
  cv::split(img, ch);
  for (const int k : {2, 1, 0}) {
    cv::Mat b;
    ch[size_t(k)].convertTo(b, CV_16U, 16.0);
    rgba.bands.push_back(b);
  }
  rgba.bands.push_back(cv::Mat(img.rows, img.cols, CV_16U, cv::Scalar(65535)));
  const std::string four = (scratch() / "q12a_raw.tif").string(), q12a = (scratch() / "q12a.tif").string();
  io::write_geotiff(four, rgba);
  ASSERT_EQ(sh("gdal_translate -q -colorinterp red,green,blue,alpha " + four + " " + q12a).code, 0);
  EXPECT_LE(cv::norm(io::read_image_bgr(q12a), img, cv::NORM_INF), 1.0);
  // A JPEG cut short (a half-copied photo): an error, not grey rows.
  const std::string full = read_text_file(oriented), cut = (scratch() / "cut.jpg").string();
  std::ofstream(cut, std::ios::binary) << full.substr(0, full.size() / 2);
  expect_one_error_line(run("register --query " + cut + " --reference " + tile + " --method homography --out " +
                            (scratch() / "cut_out").string()),
                        "not a readable image (corrupt, truncated");
}
