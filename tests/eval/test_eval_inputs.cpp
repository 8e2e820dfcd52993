// What `eval` accepts as a prediction and how it pairs files: predictions as users write them with
// numpy that would give a silently wrong number are refused, each with its reason.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <optional>
#include <vector>

#include "skyreg/eval/dataset_eval.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "test_util.hpp"

using namespace skyreg;
namespace fs = std::filesystem;

namespace {
bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }
std::string tmp(const std::string& name) { return test::temp_path("eval_inputs", name); }

io::LatLonMap map_at(double lat0, double lon0, int rows = 12, int cols = 16) {
  io::LatLonMap m = io::LatLonMap::unknown(cols, rows);
  for (int v = 0; v < rows; ++v)
    for (int u = 0; u < cols; ++u) {
      m.lat(v, u) = lat0 - v * 1e-5;
      m.lon(v, u) = lon0 + u * 1e-5;
      m.valid(v, u) = 1;
    }
  m.alt = Raster<double>();
  return m;
}

// eval of files or folders, quietly; `earth` as --earth when not empty.
eval::EvalReport eval_quietly(const std::string& gt, const std::string& pred, const std::string& earth = "") {
  eval::EvalOptions o;
  o.gt = gt;
  o.pred = pred;
  o.progress = false;
  if (!earth.empty()) {
    o.earth = geo::EarthModel::parse(earth);
    o.earth_given = true;
  }
  return eval::run_eval(o);
}

// One GT/prediction pair through the folder-less path: the row's error, "" when it was evaluated.
std::string error_of_pair(const std::string& gt, const std::string& pred, const std::string& earth = "") {
  return eval_quietly(gt, pred, earth).rows.at(0).dense_error;
}

void write_pred(const std::string& path, const io::NdArray& lat, const io::NdArray& lon) {
  io::NpzWriter w(path, false);
  w.add("lat", lat);
  w.add("lon", lon);
  w.close();
}
}  // namespace

// Lat/lon on WGS84 against a ground truth on the sphere (21 km apart at mid latitudes) is refused,
// from the Earth model each file states; spheres of other radii agree and are compared.
TEST(EvalInputs, MapsOnTheSphereAndOnWgs84AreNotCompared) {
  const io::LatLonMap m = map_at(47.6, -122.3);
  const auto sphere = geo::EarthModel::sphere(), wgs84 = geo::EarthModel::wgs84(), big = geo::EarthModel::sphere(6378137);
  io::write_latlon_npz(tmp("gt_sphere.npz"), m, false, &sphere);
  io::write_latlon_npz(tmp("pred_wgs84.npz"), m, false, &wgs84);
  io::write_latlon_npz(tmp("pred_big.npz"), m, false, &big);
  io::write_latlon_npz(tmp("pred_none.npz"), m, false);
  EXPECT_TRUE(contains(error_of_pair(tmp("gt_sphere.npz"), tmp("pred_wgs84.npz")), "are not compared"))
      << error_of_pair(tmp("gt_sphere.npz"), tmp("pred_wgs84.npz"));
  EXPECT_EQ(error_of_pair(tmp("gt_sphere.npz"), tmp("pred_big.npz")), "");
  EXPECT_EQ(error_of_pair(tmp("gt_sphere.npz"), tmp("pred_none.npz")), "");  // says none: cannot be checked
  // --earth is for frame ground truth; one stored on the other model is refused, not silently kept.
  EXPECT_TRUE(contains(error_of_pair(tmp("gt_sphere.npz"), tmp("pred_none.npz"), "wgs84"), "leave it out"));
}

// Predictions that would be scored as something they are not.
TEST(EvalInputs, PredictionsInAnotherLayoutOrTypeAreRefused) {
  const io::LatLonMap m = map_at(47.6, -122.3);
  const auto sphere = geo::EarthModel::sphere();
  io::write_latlon_npz(tmp("gt.npz"), m, false, &sphere);
  const io::NdArray lat = io::NdArray::from_raster(m.lat), lon = io::NdArray::from_raster(m.lon);
  EXPECT_EQ(error_of_pair(tmp("gt.npz"), tmp("gt.npz")), "");
  // float16 degrees
  io::NdArray lat16(io::DType::F16, {12, 16}), lon16(io::DType::F16, {12, 16});
  write_pred(tmp("f16.npz"), lat16, lon16);
  EXPECT_TRUE(contains(error_of_pair(tmp("gt.npz"), tmp("f16.npz")), "'lat' is float16")) << error_of_pair(tmp("gt.npz"), tmp("f16.npz"));
  // lat and lon swapped: latitudes of -122
  write_pred(tmp("swapped.npz"), lon, lat);
  EXPECT_TRUE(contains(error_of_pair(tmp("gt.npz"), tmp("swapped.npz")), "latitude outside -90..90"));
  // numpy's channels-first stack: (2, H, W)
  io::NdArray chw(io::DType::F64, {2, 12, 16});
  for (size_t i = 0; i < 192; ++i) {
    chw.data<double>()[i] = m.lat.data[i];
    chw.data<double>()[192 + i] = m.lon.data[i];
  }
  {
    io::NpzWriter w(tmp("chw.npz"), false);
    w.add("gps", chw);
    w.close();
  }
  EXPECT_TRUE(contains(error_of_pair(tmp("gt.npz"), tmp("chw.npz")), "channels first"));
  // A centre crop: another shape, not another resolution.
  io::LatLonMap crop = map_at(47.6, -122.3, 12, 12);
  io::write_latlon_npz(tmp("crop.npz"), crop, false);
  EXPECT_TRUE(contains(error_of_pair(tmp("gt.npz"), tmp("crop.npz")), "not the same shape at another resolution"));
  // Half resolution is fine.
  io::write_latlon_npz(tmp("half.npz"), map_at(47.6, -122.3, 6, 8), false);
  EXPECT_EQ(error_of_pair(tmp("gt.npz"), tmp("half.npz")), "");
}

// GeoTIFF predictions (another tool's, or skyreg's latlon.tif): bands found by their names, float32
// accepted, nodata left out, the Earth model skyreg states checked; unnamed or integer bands refused.
TEST(EvalInputs, GeoTiffPredictionsAreReadByTheirBandNames) {
  const io::LatLonMap m = map_at(47.6, -122.3);
  const auto sphere = geo::EarthModel::sphere();
  io::write_latlon_npz(tmp("tgt.npz"), m, false, &sphere);
  const auto raster = [&](std::vector<std::string> names, int depth, std::optional<double> nodata = std::nullopt) {
    io::GeoRaster r;
    r.width = 16;
    r.height = 12;
    r.geotransform = {-122.3, 1e-5, 0, 47.6, 0, -1e-5};
    r.has_geotransform = true;
    r.crs_wkt = "EPSG:4326";
    cv::Mat lon(12, 16, CV_64F), lat(12, 16, CV_64F);
    for (int v = 0; v < 12; ++v)
      for (int u = 0; u < 16; ++u) lat.at<double>(v, u) = m.lat(v, u), lon.at<double>(v, u) = m.lon(v, u);
    lon.convertTo(lon, depth);
    lat.convertTo(lat, depth);
    r.bands = {lon, lat};  // longitude first: only the names say which is which
    r.band_names = std::move(names);
    r.nodata = nodata;
    return r;
  };
  io::write_geotiff(tmp("named.tif"), raster({"Longitude", "Latitude"}, CV_64F));
  EXPECT_EQ(error_of_pair(tmp("tgt.npz"), tmp("named.tif")), "");
  {
    const eval::EvalReport r = eval_quietly(tmp("tgt.npz"), tmp("named.tif"));
    ASSERT_TRUE(r.rows.at(0).dense);
    EXPECT_LT(r.rows.at(0).dense->mean_m, 1e-6);  // the same map
  }
  // float32 degrees (0.4 m steps at this latitude) with a nodata value: those pixels are left out.
  io::GeoRaster f32 = raster({"lon", "lat"}, CV_32F, -9999.0);
  f32.bands[1](cv::Rect(0, 0, 4, 12)).setTo(-9999.0);
  io::write_geotiff(tmp("f32.tif"), f32);
  const io::LatLonMap got = io::read_prediction(tmp("f32.tif"));
  size_t valid = 0;
  for (const uint8_t v : got.valid.data) valid += v;
  EXPECT_EQ(valid, size_t(12 * 12));
  EXPECT_NEAR(got.lat(5, 5), m.lat(5, 5), 1e-5);
  EXPECT_EQ(error_of_pair(tmp("tgt.npz"), tmp("f32.tif")), "");
  // Unnamed bands are a guess, integers are whole degrees.
  io::write_geotiff(tmp("unnamed.tif"), raster({"", ""}, CV_64F));
  EXPECT_TRUE(contains(error_of_pair(tmp("tgt.npz"), tmp("unnamed.tif")), "no bands named lat and lon"));
  io::write_geotiff(tmp("int.tif"), raster({"lon", "lat"}, CV_32S));
  EXPECT_TRUE(contains(error_of_pair(tmp("tgt.npz"), tmp("int.tif")), "holds integers"));
  // skyreg's statement of the model, as latlon.tif carries it from a perspective reference.
  io::GeoRaster on_wgs84 = raster({"lon_deg", "lat_deg"}, CV_64F);
  on_wgs84.metadata = {{"SKYREG_LATLON_EARTH", "wgs84"}};
  io::write_geotiff(tmp("wgs84.tif"), on_wgs84);
  EXPECT_TRUE(contains(error_of_pair(tmp("tgt.npz"), tmp("wgs84.tif")), "are not compared"));
  // Folder mode: NAME.tif is the prediction of NAME.npz.
  const fs::path gt = tmp("tif_gt"), pred = tmp("tif_pred");
  fs::create_directories(gt);
  fs::create_directories(pred);
  fs::copy_file(tmp("tgt.npz"), gt / "view_7.npz", fs::copy_options::overwrite_existing);
  fs::copy_file(tmp("named.tif"), pred / "view_7.tif", fs::copy_options::overwrite_existing);
  const eval::EvalReport r = eval_quietly(gt.string(), pred.string());
  ASSERT_EQ(r.rows.size(), 1u);
  EXPECT_FALSE(r.rows[0].missing);
  EXPECT_EQ(r.rows[0].dense_error, "");
}

// Folder mode: two ground-truth files of one name in different folders and one prediction of that
// name at the root are not both scored against it; a benchmark root's manifest says which NPZ
// files are references (not queries), and a query it does not list (shards wrote it) still counts.
TEST(EvalInputs, FolderPairingIsUnambiguousAndFollowsTheManifest) {
  const fs::path gt = tmp("bench"), pred = tmp("flat");
  fs::remove_all(gt);
  fs::remove_all(pred);
  for (const char* d : {"scene_000/queries", "scene_001/queries", "scene_000/reference"}) fs::create_directories(gt / d);
  fs::create_directories(pred);
  const auto sphere = geo::EarthModel::sphere();
  io::write_latlon_npz((gt / "scene_000/queries/query_000.npz").string(), map_at(47.6, -122.3), false, &sphere);
  io::write_latlon_npz((gt / "scene_001/queries/query_000.npz").string(), map_at(41.9, -87.6), false, &sphere);
  io::write_latlon_npz((gt / "scene_000/reference/tile_gps.npz").string(), map_at(47.6, -122.3), false, &sphere);
  io::write_latlon_npz((pred / "query_000.npz").string(), map_at(47.6, -122.3), false, &sphere);
  std::ofstream((gt / "manifest.json").string())
      << R"({"pairs": [{"query": "scene_000/queries/query_000.npz", "reference": "scene_000/reference/tile.tif"}]})";
  const eval::EvalReport r = eval_quietly(gt.string(), pred.string());
  ASSERT_EQ(r.rows.size(), 2u);  // the reference's tile_gps.npz is not a query; scene_001's, not in the manifest, is
  for (const auto& row : r.rows) {
    EXPECT_FALSE(row.dense) << row.name;
    EXPECT_TRUE(contains(row.dense_error, "matched by file name alone to 2 ground-truth files")) << row.dense_error;
  }
}

// A prediction at the ground truth's own relative path is its own, whatever shares its name elsewhere.
TEST(EvalInputs, AnExactPathIsNotAmbiguous) {
  const fs::path gt = tmp("exact_gt"), pred = tmp("exact_pred");
  fs::remove_all(gt);
  fs::remove_all(pred);
  fs::create_directories(gt / "a");
  fs::create_directories(pred);
  const auto sphere = geo::EarthModel::sphere();
  io::write_latlon_npz((gt / "x.npz").string(), map_at(47.6, -122.3), false, &sphere);
  io::write_latlon_npz((gt / "a/x.npz").string(), map_at(47.6, -122.3), false, &sphere);
  io::write_latlon_npz((pred / "x.npz").string(), map_at(47.6, -122.3), false, &sphere);
  const eval::EvalReport r = eval_quietly(gt.string(), pred.string());
  ASSERT_EQ(r.rows.size(), 2u);
  size_t scored = 0;
  for (const auto& row : r.rows) scored += bool(row.dense);
  EXPECT_EQ(scored, 2u);  // x.npz exactly, a/x.npz by name (the only one found by name alone)
}
