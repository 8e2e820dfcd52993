#pragma once
// `skyreg synth`: whole synthetic benchmarks in the SkyReg formats, with exact ground truth.
//  urban / flat / demo:  scene_NNN/reference/{tile.tif, dsm.tif, tile_gps.npz, tile.png}
//                        scene_NNN/queries/query_NNN.{png,npz}   (eval NPZ + depth)
//  suburban:             scene_NNN/{GT_Images, GT_NPZ, GT_Sat_Images, GT_Sat_NPZ}   (frame NPZ)
//  and manifest.json listing every query -> reference pair and its split.
#include <cstdint>
#include <string>

#include "skyreg/geo/earth_model.hpp"
#include "skyreg/synth/epoch.hpp"
#include "skyreg/synth/sensor.hpp"

namespace skyreg::synth {

struct SynthOptions {
  std::string preset = "demo";
  int scenes = 1, views = 3;
  uint64_t seed = 0;
  int width = 512, height = 384;
  // Suburban perspective satellite views: their size (both 0: the drone views' size). Their pose and
  // vertical field of view are drawn as before, so a larger size of the same aspect is the same
  // camera at a finer ground sampling distance (another aspect widens or narrows it horizontally).
  int sat_width = 0, sat_height = 0;
  int tile_px = 0;      // 0: about 1 m per pixel
  // The tile's grid and the DSM's: "" (lat/lon, EPSG:4326), "utm" (the scene's UTM zone) or any CRS
  // PROJ knows (projected, BoundCRS, compound with a vertical CRS, whose unit the DSM then uses).
  std::string tile_crs;
  int spp_side = 2;     // 2x2 samples per pixel
  bool shadows = true;
  // The reference and the drone views are two captures taken at different times, so their vehicles
  // differ (traffic moves, some parked cars stay). false: one capture, identical vehicles.
  bool vehicles_move = true;
  // How the reference (tile or satellite view) is recorded; the drone views stay ideal renderings.
  SatelliteSensor satellite_sensor;
  // When the reference was captured, against the drone views' day (epoch.hpp; none: the same day).
  EpochGap epoch_gap;
  std::string out;
  geo::EarthModel earth = geo::EarthModel::sphere();
  int threads = 0;
  bool progress = true;
};

struct SynthSummary {
  int scenes = 0, views = 0;
  double seconds = 0;
  uint64_t rays = 0;
};

SynthSummary run_synth(const SynthOptions& o);

}  // namespace skyreg::synth
