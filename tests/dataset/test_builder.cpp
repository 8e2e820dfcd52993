// The dataset builder against exact answers: depth and per-pixel GPS of a LiDAR survey of a synthetic
// city against the synth renderer, the DSM against the true-ortho tile's, projected tiles resampled
// through PROJ, the camera conventions, camera files, the urban protocol and multi-file sampling.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "build_fixture.hpp"
#include "skyreg/camera/rotation.hpp"
#include "skyreg/dataset/builder.hpp"
#include "skyreg/dataset/cameras.hpp"
#include "skyreg/geo/distance.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/npz.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;
using namespace skyreg::dataset;
using skyreg::test::error_of;

namespace {

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  const auto it = v.begin() + std::ptrdiff_t(q * double(v.size() - 1));
  std::nth_element(v.begin(), it, v.end());
  return *it;
}
double median(const std::vector<double>& v) { return quantile(v, 0.5); }

fs::path scratch(const std::string& name) {
  const fs::path d = fs::path(test::temp_path("builder", "x")).parent_path() / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

const test::City& city() {
  static const test::City c;
  return c;
}

// Camera file rows looking at ENU ground points of the city from `agl` metres above them.
std::string camera_rows(const std::vector<std::array<double, 3>>& target_xy_yaw, double pitch, double agl, double fov) {
  std::string csv = "name,lat,lon,alt,yaw,pitch,roll,fov\n";
  int i = 0;
  for (const auto& t : target_xy_yaw) {
    const double yaw = t[2] * M_PI / 180, p = pitch * M_PI / 180;
    const Eigen::Vector3d f(std::cos(p) * std::sin(yaw), std::cos(p) * std::cos(yaw), -std::sin(p));
    const Eigen::Vector3d target(t[0], t[1], city().world.terrain_height(t[0], t[1]));
    const geo::Geodetic g = city().renderer.frame().enu_to_geodetic(target - f * (agl / std::sin(p)));
    char row[256];
    std::snprintf(row, sizeof row, "cam%d,%.10f,%.10f,%.4f,%.4f,%.4f,0,%.2f\n", i++, g.lat_deg, g.lon_deg, g.alt_m,
                  t[2], pitch, fov);
    csv += row;
  }
  return csv;
}

void write_text(const fs::path& p, const std::string& s) { std::ofstream(p) << s; }

LasPoint at(double x, double y, double z) {
  LasPoint p;
  p.x = x;
  p.y = y;
  p.z = z;
  return p;
}

}  // namespace

TEST(Builder, DepthAndGpsMatchTheSyntheticCityRendererFromADenseSurvey) {
  const fs::path d = scratch("exact");
  const auto all = [](double, double) { return true; };
  const auto returns = test::survey(city(), 130, 0.5, 2.0, all);
  std::printf("survey: %zu returns\n", returns.size());
  test::write_survey((d / "city.las").string(), returns);
  const synth::OrthoTile tile = city().renderer.render_tile(160, synth::satellite_lighting(1), 1);
  test::write_tile(tile, 0, tile.width, (d / "tile.tif").string());
  write_text(d / "cams.csv", camera_rows({{0, 0, 20}, {25, -20, 135}, {-30, 15, 250}}, 55, 100, 50));

  BuildOptions o;
  o.las = {(d / "city.las").string()};
  o.tiles = {(d / "tile.tif").string()};
  o.cameras = (d / "cams.csv").string();
  o.out = (d / "out").string();
  o.width = 256;
  o.height = 192;
  o.max_points = 0;  // every return: the comparison is about the geometry, not the subsampling
  o.progress = false;
  const BuildSummary s = run_build(o);
  EXPECT_EQ(s.tiles, 1u);
  EXPECT_EQ(s.queries_built, 3u);
  EXPECT_TRUE(s.skips.empty()) << s.skips[0].reason;

  for (int q = 0; q < 3; ++q) {
    const std::string npz = (d / "out/tile/queries" / ("query_00" + std::to_string(q) + ".npz")).string();
    const io::EvalNpz e = io::read_eval_npz(npz);
    const Raster<double> depth = io::NpzReader(npz).read_raster_f64("depth");
    const camera::PinholeCamera cam = e.camera();
    ASSERT_EQ(cam.width, 256);
    const synth::RenderedView truth = city().renderer.render(cam, synth::drone_lighting(1), 1);
    std::vector<double> dz, dgps;
    size_t truth_valid = 0;
    for (int v = 0; v < 192; ++v)
      for (int u = 0; u < 256; ++u) {
        truth_valid += truth.gps.valid(v, u);
        if (!truth.gps.valid(v, u) || !e.gps.valid(v, u)) continue;
        dz.push_back(std::abs(depth(v, u) - truth.depth(v, u)));
        dgps.push_back(geo::haversine_m(e.gps.lat(v, u), e.gps.lon(v, u), truth.gps.lat(v, u), truth.gps.lon(v, u)));
      }
    std::printf("query %d: |depth error| median %.4f m, p90 %.3f m; GPS error median %.4f m, p90 %.3f m; "
                "%zu of the %zu pixels the renderer sees\n",
                q, median(dz), quantile(dz, 0.9), median(dgps), quantile(dgps, 0.9), dz.size(), truth_valid);
    // The survey covers the view's ground: nearly every pixel the renderer sees is compared.
    EXPECT_GT(double(dz.size()), 0.9 * double(truth_valid)) << q;
    EXPECT_GT(dz.size(), size_t(256 * 192 / 2)) << q;
    EXPECT_LT(median(dz), 0.3) << q;
    EXPECT_LT(median(dgps), 0.5) << q;
    // The stored camera is the file's: looking 55 degrees down, 100 m above its ground point.
    const Eigen::Vector3d up = city().renderer.frame().enu_to_ecef_rotation().col(2);
    EXPECT_NEAR(std::asin(-cam.optical_axis_world().dot(up)) * 180 / M_PI, 55, 0.01);
    const auto rc = io::check_reprojection(e.gps, cam, e.earth());
    EXPECT_LT(rc.median_px, 1e-3);
  }

  // The reference: the tile's own grid kept exactly, the DSM the true-ortho surface's.
  const io::LatLonMap grid = io::read_prediction_npz((d / "out/tile/reference/tile_gps.npz").string());
  const io::GeoRaster dsm = io::read_georeferenced((d / "out/tile/reference/dsm.tif").string());
  ASSERT_EQ(grid.rows(), tile.height);
  ASSERT_EQ(dsm.width, tile.width);
  std::vector<double> dh;
  double worst_grid = 0;
  for (int v = 0; v < tile.height; ++v)
    for (int u = 0; u < tile.width; ++u) {
      worst_grid = std::max({worst_grid, std::abs(grid.lat(v, u) - tile.gps.lat(v, u)), std::abs(grid.lon(v, u) - tile.gps.lon(v, u))});
      dh.push_back(std::abs(double(dsm.bands[0].at<float>(v, u)) - tile.gps.alt(v, u)));
    }
  EXPECT_LT(worst_grid, 1e-11);
  std::printf("reference DSM: |error| median %.4f m, p90 %.3f m\n", median(dh), quantile(dh, 0.9));
  EXPECT_LT(median(dh), 0.05);
  const io::GeoRaster rgb = io::read_georeferenced((d / "out/tile/reference/tile.tif").string());
  std::vector<cv::Mat> ch;
  cv::split(tile.bgr, ch);
  EXPECT_EQ(cv::norm(rgb.bands[0], ch[2], cv::NORM_INF), 0.0);  // pixels copied, not interpolated

  // The manifest pairs every query with the tile, as `skyreg bench` reads it.
  const auto m = io::read_json((d / "out/manifest.json").string());
  ASSERT_EQ(m["pairs"].size(), 3u);
  EXPECT_EQ(m["pairs"][1]["query"], "tile/queries/query_001.npz");
  EXPECT_EQ(m["pairs"][1]["reference"], "tile/reference/tile.tif");
  EXPECT_EQ(m["earth"], "sphere");
}

TEST(Builder, UrbanProtocolLooksFromTheGivenHeightAtTheGroundPoints) {
  const fs::path d = scratch("protocol");
  test::write_survey((d / "city.las").string(), test::survey(city(), 130, 1.0, 0, [](double, double) { return true; }));
  const synth::OrthoTile tile = city().renderer.render_tile(160, synth::satellite_lighting(1), 1);
  test::write_tile(tile, 0, tile.width, (d / "tile.tif").string());
  // Three ground points in the tile and one outside it (ignored).
  std::string pts = "id,latitude,longitude\n";
  for (const auto& xy : {Eigen::Vector2d(10, 5), Eigen::Vector2d(-40, 30), Eigen::Vector2d(35, -45), Eigen::Vector2d(400, 0)}) {
    const geo::Geodetic g = city().renderer.frame().enu_to_geodetic({xy.x(), xy.y(), 0});
    pts += "p," + std::to_string(g.lat_deg) + "," + std::to_string(g.lon_deg) + "\n";
  }
  write_text(d / "points.csv", pts);
  BuildOptions o;
  o.las = {d.string()};  // folders: searched for inputs, but not inside the output folder
  o.tiles = {d.string()};
  o.points = (d / "points.csv").string();
  o.per_tile = 5;
  o.out = (d / "out").string();
  o.width = 129;  // odd: a pixel centre on the principal point
  o.height = 97;
  o.progress = false;
  const BuildSummary s = run_build(o);
  ASSERT_EQ(s.queries_built + s.skips.size(), 3u);
  EXPECT_GE(s.queries_built, 2u);
  const std::vector<geo::Geodetic> ground = read_points_csv(o.points);
  for (size_t q = 0; q < s.queries_built; ++q) {
    const io::EvalNpz e = io::read_eval_npz((d / "out/tile/queries" / ("query_00" + std::to_string(q) + ".npz")).string());
    const camera::PinholeCamera cam = e.camera();
    EXPECT_DOUBLE_EQ(cam.K(0, 2), 64.0);
    EXPECT_NEAR(cam.K(0, 0), 129 * 1286.56 / 1920, 1e-9);
    const geo::Geodetic c = geo::EarthModel::sphere().to_geodetic(cam.center());
    ASSERT_TRUE(e.gps.valid(48, 64));
    const double lat = e.gps.lat(48, 64), lon = e.gps.lon(48, 64);
    EXPECT_NEAR(c.alt_m - e.gps.alt(48, 64), 100, 0.5);  // 100 m above the ground point
    double nearest = 1e9;
    for (const auto& g : ground) nearest = std::min(nearest, geo::haversine_m(lat, lon, g.lat_deg, g.lon_deg));
    EXPECT_LT(nearest, 0.5) << "the principal ray hits one of the listed points";
    const double horizontal = geo::haversine_m(c.lat_deg, c.lon_deg, lat, lon);
    EXPECT_NEAR(std::atan2(c.alt_m - e.gps.alt(48, 64), horizontal) * 180 / M_PI, 45, 0.3);
  }
  // Again: the output's own tile.tif files are not taken for inputs, and everything is there.
  const BuildSummary again = run_build(o);
  EXPECT_EQ(again.tiles, 1u);
  EXPECT_EQ(again.tiles_complete, 1u);
  EXPECT_EQ(again.queries_existing, s.queries_built);

  // On WGS84 the files say so, and their lat/lon/alt agree with the camera on that model only.
  o.earth = geo::EarthModel::wgs84();
  o.tiles = {(d / "tile.tif").string()};
  o.out = (d / "out_wgs84").string();
  ASSERT_GE(run_build(o).queries_built, 1u);
  const io::EvalNpz w = io::read_eval_npz((d / "out_wgs84/tile/queries/query_000.npz").string());
  EXPECT_TRUE(w.wgs84);
  EXPECT_LT(io::check_reprojection(w.gps, w.camera(), geo::EarthModel::wgs84()).median_px, 1e-3);
  EXPECT_GT(io::check_reprojection(w.gps, w.camera(), geo::EarthModel::sphere()).median_px, 1.0);
  EXPECT_EQ(io::read_json((d / "out_wgs84/manifest.json").string())["earth"], "wgs84");

  // --crop: the southern half of the tile only; a crop beside every tile leaves nothing to build.
  o.earth = geo::EarthModel::sphere();
  o.points.clear();
  o.per_tile = 1;
  GeoBox half{tile.lat_top - tile.height * tile.dlat, tile.lon_left, tile.lat_top - tile.height * tile.dlat / 2,
              tile.lon_left + tile.width * tile.dlon};
  o.crop = half;
  o.out = (d / "out_crop").string();
  ASSERT_EQ(run_build(o).queries_built, 1u);
  const io::GeoRaster cropped = io::read_georeferenced((d / "out_crop/tile/reference/tile.tif").string(), false);
  EXPECT_EQ(cropped.height, tile.height / 2);
  EXPECT_EQ(cropped.width, tile.width);
  const io::EvalNpz in_crop = io::read_eval_npz((d / "out_crop/tile/queries/query_000.npz").string());
  EXPECT_TRUE(half.contains(in_crop.gps.lat(48, 64), in_crop.gps.lon(48, 64)));  // looks at a point in the crop
  o.crop = GeoBox{half.lat_min + 1, half.lon_min, half.lat_max + 1, half.lon_max};
  o.out = (d / "out_none").string();
  const BuildSummary none = run_build(o);
  EXPECT_EQ(none.tiles, 0u);
  ASSERT_EQ(none.skips.size(), 1u);
  EXPECT_EQ(none.skips[0].reason, "outside the crop box");
}

TEST(Builder, ProjectedTilesAreResampledOntoALatLonGridThroughProj) {
  // A UTM 16N tile whose red and green grow linearly with easting and northing: bilinear resampling
  // reproduces a linear field, so every grid pixel must hold the value at its own PROJ position.
  constexpr double kE0 = 447000, kN0 = 4633000;
  io::GeoRaster r;
  r.width = 300;
  r.height = 200;
  r.geotransform = {kE0, 1, 0, kN0 + 200, 0, -1};
  r.has_geotransform = true;
  r.crs_wkt = "EPSG:32616";
  cv::Mat red(200, 300, CV_8U), green(200, 300, CV_8U), blue(200, 300, CV_8U, cv::Scalar(90));
  for (int v = 0; v < 200; ++v)
    for (int u = 0; u < 300; ++u) {
      red.at<uint8_t>(v, u) = uint8_t(40 + (u + 0.5) * 0.5 + 0.5);  // rounded, like the expectation below
      green.at<uint8_t>(v, u) = uint8_t(40 + (199.5 - v) * 0.5 + 0.5);
    }
  r.bands = {red, green, blue};
  const geo::CrsTransform to_utm("EPSG:4326", "EPSG:32616");
  auto check = [&](const GeographicTile& g, double tol, const std::string& what) {
    size_t checked = 0, inside = 0;
    double worst = 0;
    for (int v = 0; v < g.height(); ++v)
      for (int u = 0; u < g.width(); ++u) {
        if (!g.inside(v, u)) continue;
        ++inside;
        const Eigen::Vector3d p = to_utm.forward({g.lon(u), g.lat(v), 0});
        const double e = p.x() - kE0, n = p.y() - kN0;
        if (e < 3 || e > 297 || n < 3 || n > 197) continue;  // away from the clamped border
        const cv::Vec3b c = g.bgr.at<cv::Vec3b>(v, u);
        worst = std::max({worst, std::abs(c[2] - (40 + e * 0.5)), std::abs(c[1] - (40 + n * 0.5)), std::abs(c[0] - 90.0)});
        ++checked;
      }
    EXPECT_GT(checked, 0u) << what;
    EXPECT_LT(worst, tol) << what;
    return inside;
  };
  const GeographicTile full = to_geographic_grid(r, "utm.tif");
  EXPECT_NEAR(full.geotransform[1] * std::cos(41.85 * M_PI / 180) * 111194.9, 1.0, 0.01);  // about 1 m pixels
  const size_t inside = check(full, 1.2, "full");
  EXPECT_NEAR(double(inside), 300.0 * 200.0, 600.0);  // the footprint keeps its area
  const GeoBox box = raster_bounds(r, "utm.tif");
  GeoBox crop = box;
  crop.lat_max = (box.lat_min + box.lat_max) / 2;
  const GeographicTile south = to_geographic_grid(r, "utm.tif", &crop);
  EXPECT_NEAR(south.geotransform[3], crop.lat_max, 1e-12);
  EXPECT_NEAR(south.height(), full.height() / 2.0, 1.0);
  check(south, 1.2, "cropped");
  const GeographicTile coarse = to_geographic_grid(r, "utm.tif", nullptr, 4.0);
  EXPECT_NEAR(coarse.width(), full.width() / 4.0, 1.0);
  check(coarse, 2.5, "4 m pixels");
  // Pixels holding the nodata value in every band (a collar) are outside the tile too; one band's
  // 0 (a pure blue, say) is a colour. So are pixels transparent in an alpha band (an RGBA
  // orthophoto, a colour table's, a GeoTIFF's internal mask: read_georaster gives them all so).
  const auto kept = [&](const io::GeoRaster& t) {
    size_t n = 0;
    for (const uint8_t m : to_geographic_grid(t, "collar.tif").inside.data) n += m;
    return double(n);
  };
  io::GeoRaster collar = r;
  for (auto& b : collar.bands) b = b.clone();
  collar.bands[0](cv::Rect(0, 0, 50, 200)).setTo(0);
  collar.nodata = 0;
  EXPECT_NEAR(kept(collar), double(inside), 1);
  for (auto& b : collar.bands) b(cv::Rect(0, 0, 50, 200)).setTo(0);
  EXPECT_NEAR(kept(collar), double(inside) - 50 * 200, 300);
  io::GeoRaster rgba = r;
  cv::Mat alpha(200, 300, CV_8U, cv::Scalar(255));
  alpha(cv::Rect(250, 0, 50, 200)).setTo(0);
  rgba.bands.push_back(alpha);
  rgba.band_names.assign(4, "");
  EXPECT_NEAR(kept(rgba), double(inside), 1);  // a fourth band that is not alpha (near infrared)
  rgba.alpha_band = 4;
  EXPECT_NEAR(kept(rgba), double(inside) - 50 * 200, 300);
  // 16-bit bands are stretched into 8 bits.
  io::GeoRaster r16 = r;
  for (auto& b : r16.bands) b.convertTo(b, CV_16U, 100);
  const GeographicTile stretched = to_geographic_grid(r16, "utm16.tif");
  double lo = 0, hi = 0;
  cv::minMaxLoc(stretched.bgr.reshape(1), &lo, &hi);
  EXPECT_EQ(hi, 255.0);
  EXPECT_TRUE(contains(error_of([&] { GeoBox far{10, 10, 11, 11}; to_geographic_grid(r, "utm.tif", &far); }), "utm.tif: the crop box does not overlap"));
}

TEST(Builder, AttitudeConventionKnownAnswers) {
  // Nadir, yaw 0: north is at the top of the image (camera y, down the image, points south).
  const Eigen::Matrix3d nadir = attitude_to_enu(0, 90, 0);
  EXPECT_TRUE(nadir.col(0).isApprox(Eigen::Vector3d(1, 0, 0), 1e-12));
  EXPECT_TRUE(nadir.col(1).isApprox(Eigen::Vector3d(0, -1, 0), 1e-12));
  EXPECT_TRUE(nadir.col(2).isApprox(Eigen::Vector3d(0, 0, -1), 1e-12));
  // Level, heading east: right is south.
  const Eigen::Matrix3d east = attitude_to_enu(90, 0, 0);
  EXPECT_TRUE(east.col(2).isApprox(Eigen::Vector3d(1, 0, 0), 1e-12));
  EXPECT_TRUE(east.col(0).isApprox(Eigen::Vector3d(0, -1, 0), 1e-12));
  // Roll 90: the image's right side points down.
  EXPECT_TRUE(attitude_to_enu(0, 0, 90).col(0).isApprox(Eigen::Vector3d(0, 0, -1), 1e-12));
  EXPECT_LT(camera::rotation_defect(attitude_to_enu(37, 52, -11)), 1e-12);
  // A nadir camera 100 m up: the point below it at the principal point, a point north of it higher up.
  const auto earth = geo::EarthModel::sphere();
  const camera::PinholeCamera cam = camera_from_attitude({41.9, -87.6, 300}, 0, 90, 0, 60, 640, 480, earth);
  EXPECT_NEAR(cam.K(1, 1), 240 / std::tan(30 * M_PI / 180), 1e-9);
  const auto below = cam.project(earth.to_ecef({41.9, -87.6, 200}));
  ASSERT_TRUE(below);
  EXPECT_NEAR(below->x(), 319.5, 1e-6);  // the centre of a 640x480 image, pixel u the centre of column u
  EXPECT_NEAR(below->y(), 239.5, 1e-6);
  const auto north = cam.project(earth.to_ecef({41.9001, -87.6, 200}));
  ASSERT_TRUE(north);
  EXPECT_NEAR(north->x(), 319.5, 1e-3);
  // 0.0001 degree north is 11.12 m at 100 m below: 415.69 px * 0.1112 above the centre.
  EXPECT_NEAR(north->y(), 239.5 - 240 / std::tan(30 * M_PI / 180) * (6371208.8 * 1e-4 * M_PI / 180) / 100, 0.01);
}

TEST(Builder, CameraFilesReadCsvAndJsonAndRefuseMalformedRows) {
  const fs::path d = scratch("camfiles");
  const auto earth = geo::EarthModel::sphere();
  write_text(d / "c.csv", "# drone log\nName,lat,lon,alt,yaw,pitch,roll,fov,width,tile\nA,41.9,-87.6,300,10,45,2,50,320,t1\n\nB,41.91,-87.61,310,20,60,0,40,640,\n");
  const auto cams = read_camera_file((d / "c.csv").string(), earth, 100, 80);
  ASSERT_EQ(cams.size(), 2u);
  EXPECT_EQ(cams[0].name, "A");
  EXPECT_EQ(cams[0].tile, "t1");
  EXPECT_EQ(cams[0].camera.width, 320);
  EXPECT_EQ(cams[0].camera.height, 80);  // the default
  EXPECT_TRUE(cams[0].camera.cam2world.isApprox(camera_from_attitude({41.9, -87.6, 300}, 10, 45, 2, 50, 320, 80, earth).cam2world));
  EXPECT_EQ(cams[1].tile, "");

  // JSON: pose keys, or cam2world + K as the manifest writes them (so a manifest's cameras read back).
  nlohmann::json j = {{"cameras",
                       {{{"name", "p"}, {"lat", 41.9}, {"lon", -87.6}, {"alt", 300}, {"yaw", 10}, {"pitch", 45}, {"fov", 50}},
                        {{"name", "m"}, {"width", 320}, {"height", 80},
                         {"K", {{200, 0, 160}, {0, 200, 40}, {0, 0, 1}}},
                         {"cam2world", {{1, 0, 0, 1e6}, {0, -1, 0, 2e6}, {0, 0, -1, 6e6}, {0, 0, 0, 1}}}}}}};
  io::write_json((d / "c.json").string(), j);
  const auto jc = read_camera_file((d / "c.json").string(), earth, 100, 80);
  ASSERT_EQ(jc.size(), 2u);
  EXPECT_TRUE(jc[0].camera.cam2world.isApprox(camera_from_attitude({41.9, -87.6, 300}, 10, 45, 0, 50, 100, 80, earth).cam2world));
  EXPECT_EQ(jc[1].camera.K(0, 2), 160);
  EXPECT_EQ(jc[1].camera.cam2world(1, 3), 2e6);

  auto err = [&](const std::string& text, const std::string& ext = ".csv") {
    write_text(d / ("bad" + ext), text);
    return error_of([&] { read_camera_file((d / ("bad" + ext)).string(), earth, 100, 80); });
  };
  EXPECT_TRUE(contains(err("name,lat,lon,alt,yaw,pitch,fov\nA,41.9,x,300,0,45,50\n"), "bad.csv:2: column 'lon': 'x' is not a number"));
  EXPECT_TRUE(contains(err("name,lat,lon,alt,yaw,pitch,fov\nA,41.9,-87\n"), "bad.csv:2: 3 fields but the header has 7"));
  EXPECT_TRUE(contains(err("name,lat,lon,alt,yaw,fov\nA,41.9,-87,300,0,50\n"), "missing 'pitch'"));
  EXPECT_TRUE(contains(err("name,lat,lon,elevation\n"), "unknown column 'elevation'"));
  EXPECT_TRUE(contains(err("name,lat,lon,alt,yaw,pitch,fov\nA,41.9,-87,300,0,45,50\nA,41.9,-87,300,0,45,50\n"), "two cameras are named 'A'"));
  EXPECT_TRUE(contains(err("name,lat,lon,alt,yaw,pitch,fov\n../x,41.9,-87,300,0,45,50\n"), "cannot be a file name"));
  EXPECT_TRUE(contains(err("[{\"K\": [1,2,3], \"cam2world\": [1]}]", ".json"), "'cam2world' must be 4x4 numbers"));
  EXPECT_TRUE(contains(err("[{\"cam2world\": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], \"K\": [[1,0,0],[0,1,0],[0,0,1]]}]", ".json"),
                       "camera 'camera_000'"));

  write_text(d / "p.csv", "41.9,-87.6\n41.95,-87.65\n");
  EXPECT_EQ(read_points_csv((d / "p.csv").string()).size(), 2u);
  write_text(d / "p2.csv", "lat,elev\n1,2\n");
  EXPECT_TRUE(contains(error_of([&] { read_points_csv((d / "p2.csv").string()); }), "names no lat and lon columns"));
}

TEST(Builder, GeoBoxesAreHalfOpenAndGrowByMetres) {
  const GeoBox a{41, -88, 42, -87}, b{42, -88, 43, -87};
  EXPECT_TRUE(a.contains(41.5, -87.5));
  EXPECT_FALSE(a.contains(42, -87.5));  // the shared edge belongs to b
  EXPECT_TRUE(b.contains(42, -87.5));
  EXPECT_FALSE(a.intersects(b));
  const GeoBox g = a.expanded(1000);
  EXPECT_NEAR((g.lat_max - a.lat_max) * geo::kSkyRegEarthRadiusM * M_PI / 180, 1000, 1e-6);
  EXPECT_TRUE(g.intersects(b));
  EXPECT_TRUE(a.intersection(b).empty());
}

TEST(Builder, OneReservoirSamplesSeveralFilesUniformlyWithinTheirBoxes) {
  const fs::path d = scratch("reservoir");
  // File A: 40000 points on 100 m x 100 m; file B: 4000 on an equal area next to it.
  std::vector<LasPoint> a, b;
  for (int i = 0; i < 40000; ++i) a.push_back(at(447000 + (i % 200) * 0.5, 4633000 + (i / 200) * 0.5, 180));
  for (int i = 0; i < 4000; ++i) b.push_back(at(447100 + (i % 63) * 1.6, 4633000 + (i / 63) * 1.6, 180));
  test::write_survey((d / "a.las").string(), a);
  test::write_survey((d / "b.las").string(), b);
  std::vector<LasSource> src(2);
  src[0].path = (d / "a.las").string();
  src[1].path = (d / "b.las").string();
  const auto tiles = sample_las_files(src, 4400, 5);
  ASSERT_EQ(tiles.size(), 2u);
  EXPECT_NEAR(double(tiles[0].xyz.size()), 4000, 150);  // in proportion to the files' sizes
  EXPECT_EQ(tiles[0].xyz.size() + tiles[1].xyz.size(), 4400u);
  // The box keeps only the western half of A.
  src[0].filter.x_max = 447050;
  const auto west = sample_las_files(src, 0, 5);
  EXPECT_EQ(west[0].xyz.size(), 101u * 200u);
  for (const auto& p : west[0].xyz) EXPECT_LE(p.x(), 447050);
  // One file: the same sample as sample_las_file.
  EXPECT_TRUE(sample_las_files({src[1]}, 500, 9)[0].xyz == sample_las_file(src[1].path, 500, 9).xyz);
}
