#pragma once
#include <array>
// Rendering of a World with exact ground truth: perspective views (drone, satellite) and a true-ortho
// reference tile on a regular lat/lon grid. Every pixel's ground truth comes from the ray through its
// centre; its colour averages a stratified grid of sub-pixel rays (antialiasing).
#include <atomic>
#include <cstdint>

#include <opencv2/core.hpp>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/synth/epoch.hpp"
#include "skyreg/synth/world.hpp"

namespace skyreg::synth {

struct Lighting {
  Eigen::Vector3d sun = Eigen::Vector3d(0.3, -0.4, 0.85).normalized();  // ENU direction towards the sun
  double ambient = 0.35;
  Eigen::Vector3d gain = Eigen::Vector3d::Ones();     // colour balance (RGB)
  Eigen::Vector3d haze = Eigen::Vector3d(0.7, 0.75, 0.8);
  double haze_m = 3000;                               // distance at which haze covers 63%
  bool shadows = true;
  uint32_t texture_seed = 1;
  uint32_t capture = 0;  // which acquisition: vehicles differ between captures (see surface_albedo)
  double saturation = 1;  // of the recorded colour (an epoch gap's other sensor)
  EpochGap epoch;         // the reference's: how its capture differs from the drone's world
};
// The modality gap: the drone and the satellite see the same world under different light and haze.
Lighting drone_lighting(uint64_t seed);
Lighting satellite_lighting(uint64_t seed);
// The reference's lighting at an epoch `gap` from the drone's (none: satellite_lighting(seed)): its
// sun, colour balance and saturation drawn for that gap.
Lighting satellite_lighting(uint64_t seed, const EpochGap& gap);

struct RenderedView {
  cv::Mat bgr;             // 8-bit colour
  Raster<double> depth;    // metres along the optical axis; NaN where the ray hits nothing
  io::LatLonMap gps;       // lat/lon/alt of the centre ray's hit; valid where it hits
  camera::PinholeCamera camera;  // cam2world in ECEF
};

struct OrthoTile {
  cv::Mat bgr;
  io::LatLonMap gps;       // the grid's lat/lon; alt = surface altitude (the DSM)
  double lat_top = 0, lon_left = 0, dlat = 0, dlon = 0;  // lat/lon grids: pixel (0,0)'s corner and pixel size, degrees
  int width = 0, height = 0;
  // The grid as GDAL writes it: its CRS ("EPSG:4326" for a lat/lon grid) and geotransform (GIS order).
  std::string crs = "EPSG:4326";
  std::array<double, 6> geotransform{};
};

class Renderer {
 public:
  Renderer(const World& world, const geo::EarthModel& earth, int threads = 0);

  const geo::EnuFrame& frame() const { return frame_; }
  const raycast::Scene& scene() const { return scene_; }
  const geo::EarthModel& earth() const { return earth_; }

  // A pinhole camera with its pose given in the world's ENU frame, expressed in ECEF.
  camera::PinholeCamera camera_from_enu(const Eigen::Vector3d& center_enu, const Eigen::Matrix3d& cam_to_enu,
                                        const Eigen::Matrix3d& K, int width, int height) const;

  // spp_side x spp_side colour samples per pixel.
  RenderedView render(const camera::PinholeCamera& cam, const Lighting& light, int spp_side = 2) const;
  // A true orthophoto of the tile's square. `crs` empty: on a lat/lon grid (EPSG:4326). Otherwise
  // north-up on that CRS's grid (projected, BoundCRS, compound, ...: anything PROJ knows) around
  // the scene's origin, with pixels of the same ground size; every sample's lat/lon through PROJ.
  OrthoTile render_tile(int size_px, const Lighting& light, int spp_side = 2, const std::string& crs = "") const;

  uint64_t rays_cast() const { return rays_.load(); }

 private:
  Eigen::Vector3d shade(const raycast::Hit& h, const Eigen::Vector3d& dir, const Lighting& l) const;

  const World& world_;
  geo::EarthModel earth_;
  geo::EnuFrame frame_;
  raycast::Scene scene_;
  int threads_;
  mutable std::atomic<uint64_t> rays_{0};
};

// 8-bit sRGB-ish encoding of linear colour.
cv::Vec3b encode_colour(const Eigen::Vector3d& linear);

}  // namespace skyreg::synth
