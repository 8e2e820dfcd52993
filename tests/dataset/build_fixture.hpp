#pragma once
// Test data for the dataset builder: a small synthetic city, surveyed like an airborne LiDAR
// (vertical rays on a grid plus oblique passes that reach the walls), written as LAS files in UTM,
// and its true-ortho reference tile as GeoTIFFs. The synth renderer gives the exact answers.
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "skyreg/dataset/las.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/synth/render.hpp"

namespace skyreg::test {

// 160 m tile, buildings of 8-40 m, no trees (a 2.5D surface cannot hold a canopy's underside).
inline synth::Preset small_city() {
  synth::Preset p;
  p.name = "test-city";
  p.tile_m = 160;
  p.margin_m = 120;
  p.relief_m = 3;
  p.block_m = 60;
  p.road_m = 12;
  p.height_min = 8;
  p.height_max = 40;
  p.height_skew = 1;
  p.building_fill = 0.8;
  return p;
}

struct City {
  synth::World world{small_city(), 11, synth::locations()[0]};  // Chicago: UTM zone 16 north
  synth::Renderer renderer{world, geo::EarthModel::sphere()};
};

// LiDAR returns over |x|, |y| <= half_m (ENU metres): first hits of vertical rays every `step_m`, and
// of rays 20 degrees off nadir from four headings every `oblique_step_m` (0: none). `keep(x, y)` picks
// the points of one file. Coordinates are EPSG:32616 metres; heights are the sphere's, as the builder's
// default earth model reads them back.
template <class Keep>
std::vector<dataset::LasPoint> survey(const City& c, double half_m, double step_m, double oblique_step_m, Keep keep) {
  const raycast::Scene& scene = c.renderer.scene();
  const double top = c.world.location().ground_alt_m + c.world.max_height_m() + 100;
  std::vector<Eigen::Vector3d> hits;
  auto cast = [&](double x, double y, const Eigen::Vector3d& dir) {
    const raycast::Hit h = scene.intersect(Eigen::Vector3d(x, y, top), dir);
    if (h.hit && std::abs(h.point.x()) <= half_m && std::abs(h.point.y()) <= half_m) hits.push_back(h.point);
  };
  for (double x = -half_m; x <= half_m + 1e-9; x += step_m)
    for (double y = -half_m; y <= half_m + 1e-9; y += step_m) cast(x, y, Eigen::Vector3d(0, 0, -1));
  if (oblique_step_m > 0) {
    const double off = 20 * M_PI / 180;
    for (int k = 0; k < 4; ++k) {
      const double az = k * M_PI / 2 + 0.3;
      const Eigen::Vector3d d(std::sin(off) * std::sin(az), std::sin(off) * std::cos(az), -std::cos(off));
      const double back = top * std::tan(off);  // start upwind so the rays land over the same area
      for (double x = -half_m; x <= half_m + 1e-9; x += oblique_step_m)
        for (double y = -half_m; y <= half_m + 1e-9; y += oblique_step_m)
          cast(x - back * std::sin(az), y - back * std::cos(az), d);
    }
  }
  std::vector<double> lon, lat, alt;
  for (const auto& p : hits) {
    if (!keep(p.x(), p.y())) continue;
    const geo::Geodetic g = c.renderer.frame().enu_to_geodetic(p);
    lat.push_back(g.lat_deg);
    lon.push_back(g.lon_deg);
    alt.push_back(g.alt_m);
  }
  const geo::CrsTransform to_utm("EPSG:4326", "EPSG:32616");
  to_utm.forward(lon.size(), lon.data(), lat.data(), nullptr);
  std::vector<dataset::LasPoint> pts(lon.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    pts[i].x = lon[i];
    pts[i].y = lat[i];
    pts[i].z = alt[i];
    pts[i].classification = 1;
  }
  return pts;
}

inline void write_survey(const std::string& path, const std::vector<dataset::LasPoint>& pts) {
  dataset::LasWriteOptions o;
  o.crs = "EPSG:32616";
  dataset::write_las(path, pts, o);
}

// Columns [c0, c1) of the true-ortho tile as an RGB GeoTIFF on its EPSG:4326 grid.
inline void write_tile(const synth::OrthoTile& t, int c0, int c1, const std::string& path) {
  io::GeoRaster r;
  r.width = c1 - c0;
  r.height = t.height;
  r.geotransform = {t.lon_left + c0 * t.dlon, t.dlon, 0, t.lat_top, 0, -t.dlat};
  r.has_geotransform = true;
  r.crs_wkt = "EPSG:4326";
  std::vector<cv::Mat> ch;
  cv::split(t.bgr(cv::Rect(c0, 0, c1 - c0, t.height)).clone(), ch);
  r.bands = {ch[2], ch[1], ch[0]};
  io::write_geotiff(path, r);
}

inline std::string file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

struct CommandResult {
  int code = -1;
  std::string out, err;
};

// Runs the skyreg binary with `args`, capturing stdout and stderr.
inline CommandResult run_skyreg(const std::string& args, const std::string& err_file) {
  const std::string cmd = std::string(SKYREG_BINARY) + " " + args + " 2>" + err_file;
  CommandResult r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  for (size_t n; (n = fread(buf, 1, sizeof buf, p)) > 0;) r.out.append(buf, n);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.err = file_bytes(err_file);
  return r;
}

}  // namespace skyreg::test
