#pragma once
// Procedural worlds with exact geometry: terrain, a street grid, buildings, trees, parking lots and
// water, built as one triangle mesh in the ENU frame of a real location.
#include <cstdint>
#include <string>
#include <vector>

#include "skyreg/geo/earth_model.hpp"
#include "skyreg/raycast/scene.hpp"

namespace skyreg::synth {

// Low 4 bits of a triangle's material: the class; high 12 bits: a per-object variant (colour).
enum Material : uint16_t { kTerrain = 0, kRoof = 1, kFacade = 2, kPitchedRoof = 3, kTree = 4 };
inline uint16_t material_code(Material m, uint32_t variant) { return uint16_t(m | ((variant & 0xFFFu) << 4)); }
inline Material material_class(uint16_t code) { return Material(code & 0xF); }
inline uint32_t material_variant(uint16_t code) { return code >> 4; }

enum class Ground { Grass, Road, Marking, Sidewalk, Parking, ParkingLine, Plaza, Water };

struct Preset {
  std::string name;
  double tile_m = 500;         // side of the orthorectified reference tile
  double margin_m = 300;       // world beyond the tile, so oblique views see geometry
  double relief_m = 6;         // terrain amplitude
  double block_m = 110;        // street-grid period
  double road_m = 16;          // road width
  double height_min = 5, height_max = 200;  // building heights
  double height_skew = 3;      // heights = min + (max-min) * u^skew: most low, a few tall
  double building_fill = 0.85; // share of lots with a building
  bool houses = false;         // pitched roofs (suburban)
  double tree_density = 0.0;   // trees per 100 m^2 of grass
  double parking_share = 0.1, water_share = 0.04, plaza_share = 0.1;
  bool buildings = true;
};

// urban, suburban, flat, demo; throws skyreg::Error listing the names otherwise.
Preset preset_by_name(const std::string& name);

struct Location {
  std::string name;
  double lat_deg, lon_deg, ground_alt_m;
};
const std::vector<Location>& locations();

class World {
 public:
  World(const Preset& preset, uint64_t seed, const Location& where);

  const Preset& preset() const { return preset_; }
  const Location& location() const { return location_; }
  const raycast::TriangleMesh& mesh() const { return mesh_; }
  double half_extent_m() const { return preset_.tile_m / 2 + preset_.margin_m; }
  double max_height_m() const { return max_height_; }

  double terrain_height(double x, double y) const;   // ENU z of the bare ground
  Ground ground_at(double x, double y) const;        // what the ground shows there

 private:
  struct Block {
    enum Kind { Buildings, Parking, Water, Park, Plaza } kind = Buildings;
  };
  // Grid coordinates: (x, y) rotated into the street grid; u, v in [0, block) within block (bi, bj).
  void to_grid(double x, double y, double& gx, double& gy) const;
  void from_grid(double gx, double gy, double& x, double& y) const;
  const Block& block(int bi, int bj) const;
  void build_terrain();
  void build_buildings_and_trees(uint64_t seed);

  Preset preset_;
  Location location_;
  double angle_ = 0, phase_[4] = {0, 0, 0, 0};
  raycast::TriangleMesh mesh_;
  double max_height_ = 0;
  int blocks_per_side_ = 0;
  std::vector<Block> blocks_;
};

}  // namespace skyreg::synth
