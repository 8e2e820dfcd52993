#include "skyreg/synth/texture.hpp"

#include <cmath>

namespace skyreg::synth {

namespace {
uint32_t hash3(int32_t x, int32_t y, uint32_t s) {
  uint32_t h = uint32_t(x) * 0x8da6b343u ^ uint32_t(y) * 0xd8163841u ^ s * 0xcb1ab31fu;
  h ^= h >> 13;
  h *= 0x5bd1e995u;
  h ^= h >> 15;
  return h;
}
double lattice(int32_t x, int32_t y, uint32_t s) { return double(hash3(x, y, s) & 0xFFFFFF) / double(0xFFFFFF); }
double fade(double t) { return t * t * (3 - 2 * t); }
Eigen::Vector3d rgb(double r, double g, double b) { return {r, g, b}; }
double frac(double x) { return x - std::floor(x); }
}  // namespace

double value_noise(double x, double y, uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const int32_t ix = int32_t(fx), iy = int32_t(fy);
  const double tx = fade(x - fx), ty = fade(y - fy);
  const double a = lattice(ix, iy, seed), b = lattice(ix + 1, iy, seed);
  const double c = lattice(ix, iy + 1, seed), d = lattice(ix + 1, iy + 1, seed);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

double fbm(double x, double y, uint32_t seed) {
  return 0.5 * value_noise(x, y, seed) + 0.3 * value_noise(2.03 * x, 2.03 * y, seed + 1) +
         0.2 * value_noise(4.01 * x, 4.01 * y, seed + 2);
}

namespace {
// Vehicles painted on paved ground: one candidate per 7 m x 4 m cell, present with probability p, in
// one of a few car colours. They are what makes every stretch of road look different from the next
// (repeated markings alone defeat the ratio test of feature matchers).
// Vehicles move between captures: a cell keeps its vehicle (or its emptiness) across captures with
// probability `stays`, otherwise each capture draws it afresh. Capture 0 is the fixed world.
bool car_at(double x, double y, uint32_t seed, double p, double stays, uint32_t capture, Eigen::Vector3d& colour) {
  const int32_t cx = int32_t(std::floor(x / 7.0)), cy = int32_t(std::floor(y / 4.0));
  const bool moved = capture != 0 && double(hash3(cx, cy, seed + 91) & 0xFFFF) / 65536.0 >= stays;
  const uint32_t h = hash3(cx, cy, seed + 77 + (moved ? capture * 7919u : 0u));
  if ((h & 0xFFFF) > p * 0xFFFF) return false;
  const double fx = frac(x / 7.0), fy = frac(y / 4.0);
  const double ox = 0.15 + 0.2 * ((h >> 16) & 0xF) / 15.0, oy = 0.2 + 0.15 * ((h >> 20) & 0xF) / 15.0;
  if (fx < ox || fx > ox + 0.6 || fy < oy || fy > oy + 0.45) return false;
  static const Eigen::Vector3d palette[6] = {{0.75, 0.75, 0.75}, {0.05, 0.05, 0.06}, {0.55, 0.08, 0.06},
                                             {0.08, 0.15, 0.45}, {0.8, 0.78, 0.7},   {0.35, 0.38, 0.4}};
  colour = palette[(h >> 24) % 6];
  if (fy > oy + 0.12 && fy < oy + 0.33 && (fx < ox + 0.15 || fx > ox + 0.45)) colour *= 0.35;  // windscreens
  return true;
}
}  // namespace

namespace {
double unit_hash(int32_t x, int32_t y, uint32_t s) { return double(hash3(x, y, s) & 0xFFFFFF) / double(0x1000000); }
}  // namespace

Eigen::Vector3d surface_albedo(const World& world, const raycast::Hit& h, uint32_t seed, uint32_t capture,
                               const EpochGap& gap) {
  const double x = h.point.x(), y = h.point.y(), z = h.point.z();
  uint32_t var = material_variant(h.material);
  const double veg = gap.vegetation;
  // A re-covered roof: another colour, and its gravel and equipment laid out afresh.
  bool recovered = false;
  const auto cls = material_class(h.material);
  if (gap.roofs_recoloured > 0 && (cls == kRoof || cls == kPitchedRoof) &&
      unit_hash(int32_t(var), 0, seed + 301) < gap.roofs_recoloured) {
    recovered = true;
    var = var * 7 + 3 + (hash3(int32_t(var), 1, seed + 302) % 5);
  }
  switch (material_class(h.material)) {
    case kTerrain: {
      const double n1 = fbm(x / 2.5, y / 2.5, seed), n2 = fbm(x / 30, y / 30, seed + 10);
      // Patches at 5-15 m (wear, stains, dry grass): structure at the reference tile's resolution.
      double patch = 0.55 + 0.9 * fbm(x / 9, y / 9, seed + 60);
      if (gap.ground_weathered > 0 && world.ground_at(x, y) != Ground::Grass)
        patch = (1 - gap.ground_weathered) * patch + gap.ground_weathered * (0.55 + 0.9 * fbm(x / 9, y / 9, seed + 260));
      Eigen::Vector3d car;
      const Ground g = world.ground_at(x, y);
      // Traffic has moved by the next capture (every road cell is drawn afresh, at the same density);
      // half of the parked cars are still there (an assumption: long-stay parking).
      // At another epoch the parking lots' cars change more (gap.parked_stays < kParkedStays).
      const double parked = gap.none() ? kParkedStays : gap.parked_stays;
      if ((g == Ground::Road && car_at(x, y, seed, 0.18, kTrafficStays, capture, car)) ||
          (g == Ground::Parking && car_at(x, y, seed + 1, 0.55, parked, capture, car)))
        return car;
      // Markings worn off (or repainted elsewhere) in 6 m pieces.
      const bool worn = gap.markings_worn > 0 && (g == Ground::Marking || g == Ground::ParkingLine) &&
                        unit_hash(int32_t(std::floor(x / 6)), int32_t(std::floor(y / 6)), seed + 303) < gap.markings_worn;
      switch (worn ? (g == Ground::Marking ? Ground::Road : Ground::Parking) : g) {
        case Ground::Grass: {
          if (veg <= 0) return rgb(0.20 + 0.12 * (patch - 1), 0.33, 0.11) * (0.65 + 0.35 * n1 + 0.4 * n2) * patch;
          // Another season: dry grass, in other patches (mowing, wear).
          const double p = (1 - veg) * patch + veg * (0.55 + 0.9 * fbm(x / 9, y / 9, seed + 160));
          const Eigen::Vector3d green = rgb(0.20 + 0.12 * (p - 1), 0.33, 0.11), dry = rgb(0.34 + 0.1 * (p - 1), 0.29, 0.15);
          return ((1 - veg) * green + veg * dry) * (0.65 + 0.35 * n1 + 0.4 * n2) * p;
        }
        case Ground::Road: return rgb(0.16, 0.16, 0.17) * (0.8 + 0.3 * n1 + 0.2 * n2) * (0.75 + 0.25 * patch);
        case Ground::Marking: return rgb(0.75, 0.74, 0.68);
        case Ground::Sidewalk: {
          const double joint = (frac(x / 1.5) < 0.06 || frac(y / 1.5) < 0.06) ? 0.8 : 1.0;
          return rgb(0.45, 0.44, 0.41) * joint * (0.85 + 0.2 * n1);
        }
        case Ground::Parking: return rgb(0.22, 0.22, 0.23) * (0.8 + 0.3 * n1) * (0.75 + 0.25 * patch);
        case Ground::ParkingLine: return rgb(0.8, 0.8, 0.74);
        case Ground::Plaza: {
          const double tile = (int(std::floor(x / 4)) + int(std::floor(y / 4))) % 2 ? 0.92 : 1.05;
          return rgb(0.50, 0.48, 0.44) * tile * (0.85 + 0.25 * n1) * (0.7 + 0.3 * patch);
        }
        case Ground::Water: return rgb(0.05, 0.12, 0.2) * (0.8 + 0.4 * value_noise(x / 1.3 + y / 4, y / 0.9, seed + 3));
      }
      return rgb(0.3, 0.3, 0.3);
    }
    case kRoof: {
      static const Eigen::Vector3d palette[6] = {rgb(0.42, 0.41, 0.40), rgb(0.30, 0.30, 0.32), rgb(0.55, 0.52, 0.46),
                                                 rgb(0.25, 0.28, 0.30), rgb(0.48, 0.40, 0.33), rgb(0.62, 0.62, 0.60)};
      const Eigen::Vector3d base = palette[var % 6];
      const double gravel = 0.8 + 0.35 * fbm(x / 0.8, y / 0.8, seed + 20 + var % 7 + (recovered ? 100 : 0));
      // Roof-top equipment blocks and skylight rows give corners to match.
      const bool unit = frac(x / 9 + var * 0.37) < 0.25 && frac(y / 7 + var * 0.11) < 0.3;
      return base * gravel * (unit ? 0.6 : 1.0);
    }
    case kFacade: {
      static const Eigen::Vector3d walls[5] = {rgb(0.55, 0.50, 0.44), rgb(0.40, 0.38, 0.36), rgb(0.60, 0.58, 0.55),
                                               rgb(0.45, 0.30, 0.25), rgb(0.35, 0.40, 0.45)};
      const Eigen::Vector3f n = h.normal;
      const double along = std::abs(n.x()) > std::abs(n.y()) ? y : x;
      const bool window = frac(along / 3.2) > 0.25 && frac(along / 3.2) < 0.8 && frac(z / 3.4) > 0.3 &&
                          frac(z / 3.4) < 0.85;
      if (window) return rgb(0.10, 0.13, 0.18) * (0.8 + 0.5 * value_noise(along / 3.2, z / 3.4, seed + 30));
      return walls[var % 5] * (0.9 + 0.15 * value_noise(along, z, seed + 31));
    }
    case kPitchedRoof: {
      static const Eigen::Vector3d tiles[4] = {rgb(0.45, 0.18, 0.12), rgb(0.30, 0.22, 0.18), rgb(0.28, 0.28, 0.30),
                                               rgb(0.40, 0.32, 0.22)};
      const double shingle = frac(z * 3.0) < 0.15 ? 0.75 : 1.0;
      return tiles[var % 4] * shingle * (0.85 + 0.3 * value_noise(x / 0.7, y / 0.7, seed + 40));
    }
    case kTree: {
      const Eigen::Vector3d leaves = rgb(0.08, 0.20, 0.06) * (0.6 + 0.8 * fbm(x / 1.2 + z, y / 1.2 - z, seed + 50));
      if (veg <= 0) return leaves;
      // Leaf-off: grey-brown branches over the darker ground seen through them.
      const Eigen::Vector3d bare = rgb(0.17, 0.15, 0.12) * (0.5 + 0.9 * fbm(x / 0.6 + z, y / 0.6 - z, seed + 150));
      return (1 - veg) * leaves + veg * bare;
    }
  }
  return rgb(0.5, 0.5, 0.5);
}

}  // namespace skyreg::synth
