#include "skyreg/synth/world.hpp"

#include <algorithm>
#include <cmath>
#include <random>

#include "skyreg/core/error.hpp"

namespace skyreg::synth {

Preset preset_by_name(const std::string& name) {
  Preset p;
  p.name = name;
  if (name == "urban") {
    // Dense blocks, heights 5-200 m: strong parallax (the paper's Urban split).
  } else if (name == "suburban") {
    p.tile_m = 450;
    p.relief_m = 10;
    p.block_m = 90;
    p.road_m = 10;
    p.height_min = 3;
    p.height_max = 15;
    p.height_skew = 1;
    p.building_fill = 0.7;
    p.houses = true;
    p.tree_density = 0.6;
    p.parking_share = 0.05;
    p.water_share = 0.05;
    p.plaza_share = 0.0;
  } else if (name == "flat") {
    // No relief and nothing above the ground: the case where a homography is exact.
    p.relief_m = 0;
    p.buildings = false;
    p.parking_share = 0.25;
    p.water_share = 0.05;
  } else if (name == "demo") {
    p.tile_m = 400;
    p.margin_m = 220;
    p.block_m = 100;
    p.height_max = 120;
    p.tree_density = 0.2;
  } else {
    fail("unknown preset '" + name + "' (use urban, suburban, flat or demo)");
  }
  return p;
}

const std::vector<Location>& locations() {
  static const std::vector<Location> l = {{"chicago", 41.8781, -87.6298, 180},
                                          {"seattle", 47.6062, -122.3321, 60},
                                          {"san_francisco", 37.7749, -122.4194, 30},
                                          {"pittsburgh", 40.4406, -79.9959, 250}};
  return l;
}

World::World(const Preset& preset, uint64_t seed, const Location& where) : preset_(preset), location_(where) {
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + 17);
  std::uniform_real_distribution<double> u01(0, 1);
  angle_ = (u01(rng) - 0.5) * M_PI / 3;  // street grids within +-30 deg of north
  for (double& ph : phase_) ph = u01(rng) * 2 * M_PI;
  blocks_per_side_ = int(std::ceil(2 * half_extent_m() / preset_.block_m)) + 6;
  blocks_.resize(size_t(blocks_per_side_) * blocks_per_side_);
  for (auto& b : blocks_) {
    const double r = u01(rng);
    if (r < preset_.parking_share) b.kind = Block::Parking;
    else if (r < preset_.parking_share + preset_.water_share) b.kind = Block::Water;
    else if (r < preset_.parking_share + preset_.water_share + preset_.plaza_share) b.kind = Block::Plaza;
    else if (r < preset_.parking_share + preset_.water_share + preset_.plaza_share + 0.08) b.kind = Block::Park;
    else b.kind = preset_.buildings ? Block::Buildings : Block::Park;
  }
  build_terrain();
  if (preset_.buildings || preset_.tree_density > 0) build_buildings_and_trees(seed);
}

void World::to_grid(double x, double y, double& gx, double& gy) const {
  const double c = std::cos(angle_), s = std::sin(angle_);
  gx = c * x + s * y + phase_[2] * preset_.block_m / (2 * M_PI);
  gy = -s * x + c * y + phase_[3] * preset_.block_m / (2 * M_PI);
}

void World::from_grid(double gx, double gy, double& x, double& y) const {
  const double c = std::cos(angle_), s = std::sin(angle_);
  gx -= phase_[2] * preset_.block_m / (2 * M_PI);
  gy -= phase_[3] * preset_.block_m / (2 * M_PI);
  x = c * gx - s * gy;
  y = s * gx + c * gy;
}

const World::Block& World::block(int bi, int bj) const {
  const int n = blocks_per_side_;
  const int i = ((bi + n / 2) % n + n) % n, j = ((bj + n / 2) % n + n) % n;
  return blocks_[size_t(i) * n + j];
}

double World::terrain_height(double x, double y) const {
  const double a = preset_.relief_m;
  if (a == 0) return 0;
  return a * (0.6 * std::sin(x / 190 + phase_[0]) * std::cos(y / 230 + phase_[1]) +
              0.4 * std::sin((x + 0.7 * y) / 97 + phase_[1]));
}

Ground World::ground_at(double x, double y) const {
  double gx, gy;
  to_grid(x, y, gx, gy);
  const double P = preset_.block_m, w = preset_.road_m / 2;
  const int bi = int(std::floor(gx / P)), bj = int(std::floor(gy / P));
  const double u = gx - bi * P, v = gy - bj * P;
  const double du = std::min(u, P - u), dv = std::min(v, P - v);  // distance to the road centre lines
  const bool road_u = du < w, road_v = dv < w;
  if (road_u || road_v) {
    if (road_u && road_v) return Ground::Road;  // intersection
    const double across = road_u ? du : dv, along = road_u ? gy : gx, to_cross = road_u ? dv : du;
    if (to_cross < w + 3.0) return std::fmod(std::abs(along), 1.0) < 0.5 ? Ground::Marking : Ground::Road;  // zebra
    if (across < 0.12 && std::fmod(std::abs(along), 6.0) < 3.0) return Ground::Marking;  // dashed centre line
    if (std::abs(across - (w - 0.6)) < 0.1) return Ground::Marking;                      // edge lines
    return Ground::Road;
  }
  if (du < w + 2.5 || dv < w + 2.5) return Ground::Sidewalk;
  switch (block(bi, bj).kind) {
    case Block::Parking: return std::fmod(u, 2.6) < 0.12 ? Ground::ParkingLine : Ground::Parking;
    case Block::Water: return (du < w + 5 || dv < w + 5) ? Ground::Grass : Ground::Water;
    case Block::Plaza: return Ground::Plaza;
    case Block::Park: return Ground::Grass;
    case Block::Buildings: return preset_.houses ? Ground::Grass : Ground::Plaza;
  }
  return Ground::Grass;
}

void World::build_terrain() {
  const double H = half_extent_m(), step = 4.0;
  const int n = int(std::ceil(2 * H / step)) + 1;
  std::vector<uint32_t> id(size_t(n) * n);
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const double x = -H + i * step, y = -H + j * step;
      id[size_t(j) * n + i] = mesh_.add_vertex(Eigen::Vector3f(float(x), float(y), float(terrain_height(x, y))));
    }
  for (int j = 0; j + 1 < n; ++j)
    for (int i = 0; i + 1 < n; ++i)
      mesh_.add_quad(id[size_t(j) * n + i], id[size_t(j) * n + i + 1], id[size_t(j + 1) * n + i + 1],
                     id[size_t(j + 1) * n + i], kTerrain);
}

namespace {
// A prism over a convex footprint (counter-clockwise, world x/y) from z0 to z1: walls and a flat roof.
void add_box(raycast::TriangleMesh& m, const std::vector<Eigen::Vector2d>& f, double z0, double z1, uint32_t var) {
  std::vector<uint32_t> lo, hi;
  for (const auto& p : f) {
    lo.push_back(m.add_vertex(Eigen::Vector3f(float(p.x()), float(p.y()), float(z0))));
    hi.push_back(m.add_vertex(Eigen::Vector3f(float(p.x()), float(p.y()), float(z1))));
  }
  const size_t k = f.size();
  for (size_t i = 0; i < k; ++i) m.add_quad(lo[i], lo[(i + 1) % k], hi[(i + 1) % k], hi[i], material_code(kFacade, var));
  for (size_t i = 1; i + 1 < k; ++i) m.add_triangle(hi[0], hi[i], hi[i + 1], material_code(kRoof, var));
}

// A house: walls to z1, then a gable roof rising `rise` along the footprint's longer axis.
void add_house(raycast::TriangleMesh& m, const std::vector<Eigen::Vector2d>& f, double z0, double z1, double rise,
               uint32_t var) {
  // f: 4 corners a b c d counter-clockwise; the ridge joins the midpoints of the two short sides.
  const bool ab_long = (f[1] - f[0]).norm() >= (f[2] - f[1]).norm();
  const std::vector<Eigen::Vector2d> c = ab_long ? f : std::vector<Eigen::Vector2d>{f[1], f[2], f[3], f[0]};
  std::vector<uint32_t> lo, hi;
  for (const auto& p : c) {
    lo.push_back(m.add_vertex(Eigen::Vector3f(float(p.x()), float(p.y()), float(z0))));
    hi.push_back(m.add_vertex(Eigen::Vector3f(float(p.x()), float(p.y()), float(z1))));
  }
  for (size_t i = 0; i < 4; ++i) m.add_quad(lo[i], lo[(i + 1) % 4], hi[(i + 1) % 4], hi[i], material_code(kFacade, var));
  const Eigen::Vector2d r0 = (c[0] + c[3]) / 2, r1 = (c[1] + c[2]) / 2;  // ridge over the short sides' midpoints
  const uint32_t a = m.add_vertex(Eigen::Vector3f(float(r0.x()), float(r0.y()), float(z1 + rise)));
  const uint32_t b = m.add_vertex(Eigen::Vector3f(float(r1.x()), float(r1.y()), float(z1 + rise)));
  m.add_quad(hi[0], hi[1], b, a, material_code(kPitchedRoof, var));  // slope over the long side c0-c1
  m.add_quad(hi[2], hi[3], a, b, material_code(kPitchedRoof, var));  // slope over c2-c3
  m.add_triangle(hi[1], hi[2], b, material_code(kFacade, var));      // gables
  m.add_triangle(hi[3], hi[0], a, material_code(kFacade, var));
}

void add_tree(raycast::TriangleMesh& m, double x, double y, double z, double h, double r, uint32_t var) {
  const int k = 8;
  const uint32_t bottom = m.add_vertex(Eigen::Vector3f(float(x), float(y), float(z + 0.25 * h)));
  const uint32_t top = m.add_vertex(Eigen::Vector3f(float(x), float(y), float(z + h)));
  std::vector<uint32_t> ring;
  for (int i = 0; i < k; ++i) {
    const double a = 2 * M_PI * i / k;
    ring.push_back(m.add_vertex(
        Eigen::Vector3f(float(x + r * std::cos(a)), float(y + r * std::sin(a)), float(z + 0.55 * h))));
  }
  for (int i = 0; i < k; ++i) {
    m.add_triangle(ring[i], ring[(i + 1) % k], top, material_code(kTree, var));
    m.add_triangle(ring[(i + 1) % k], ring[i], bottom, material_code(kTree, var));
  }
}
}  // namespace

void World::build_buildings_and_trees(uint64_t seed) {
  std::mt19937_64 rng(seed * 0xD1B54A32D192ED03ull + 5);
  std::uniform_real_distribution<double> u01(0, 1);
  const double P = preset_.block_m, w = preset_.road_m / 2 + 2.5, H = half_extent_m();
  auto world_pt = [&](double gx, double gy) {
    double x, y;
    from_grid(gx, gy, x, y);
    return Eigen::Vector2d(x, y);
  };
  double gx0, gy0;
  to_grid(0, 0, gx0, gy0);
  const int reach = int(std::ceil(H * 1.5 / P)) + 1;
  const int bi0 = int(std::floor(gx0 / P)), bj0 = int(std::floor(gy0 / P));
  uint32_t object = 1;
  for (int bi = bi0 - reach; bi <= bi0 + reach; ++bi)
    for (int bj = bj0 - reach; bj <= bj0 + reach; ++bj) {
      const Block& b = block(bi, bj);
      const Eigen::Vector2d centre = world_pt((bi + 0.5) * P, (bj + 0.5) * P);
      if (std::abs(centre.x()) > H + P || std::abs(centre.y()) > H + P) continue;
      if (b.kind == Block::Park && preset_.tree_density > 0) {
        const int trees = int(preset_.tree_density * (P - 2 * w) * (P - 2 * w) / 100.0 * 0.5);
        for (int t = 0; t < trees; ++t) {
          const Eigen::Vector2d p = world_pt(bi * P + w + u01(rng) * (P - 2 * w), bj * P + w + u01(rng) * (P - 2 * w));
          if (std::abs(p.x()) > H - 5 || std::abs(p.y()) > H - 5) continue;
          const double h = 6 + 9 * u01(rng);
          add_tree(mesh_, p.x(), p.y(), terrain_height(p.x(), p.y()), h, 1.5 + 2.5 * u01(rng), object++);
          max_height_ = std::max(max_height_, terrain_height(p.x(), p.y()) + h);
        }
      }
      if (b.kind != Block::Buildings) continue;
      const int nx = (preset_.houses ? 3 : 1) + int(u01(rng) * 3), ny = (preset_.houses ? 3 : 1) + int(u01(rng) * 3);
      const double lx = (P - 2 * w) / nx, ly = (P - 2 * w) / ny;
      for (int i = 0; i < nx; ++i)
        for (int j = 0; j < ny; ++j) {
          if (u01(rng) > preset_.building_fill) continue;
          const double mx = (preset_.houses ? 3.0 : 1.0) + u01(rng) * 3.0, my = (preset_.houses ? 3.0 : 1.0) + u01(rng) * 3.0;
          const double g0x = bi * P + w + i * lx + mx, g1x = bi * P + w + (i + 1) * lx - mx;
          const double g0y = bj * P + w + j * ly + my, g1y = bj * P + w + (j + 1) * ly - my;
          if (g1x - g0x < 4 || g1y - g0y < 4) continue;
          std::vector<Eigen::Vector2d> f = {world_pt(g0x, g0y), world_pt(g1x, g0y), world_pt(g1x, g1y),
                                            world_pt(g0x, g1y)};
          bool inside = true;  // nothing may stand beyond the terrain's edge
          for (const auto& p : f) inside = inside && std::abs(p.x()) < H - 2 && std::abs(p.y()) < H - 2;
          if (!inside) continue;
          double zmin = 1e9;
          for (const auto& p : f) zmin = std::min(zmin, terrain_height(p.x(), p.y()));
          const Eigen::Vector2d c = (f[0] + f[2]) / 2;
          const double ground = terrain_height(c.x(), c.y());
          const double h = preset_.height_min +
                           (preset_.height_max - preset_.height_min) * std::pow(u01(rng), preset_.height_skew);
          const uint32_t var = object++;
          if (preset_.houses) {
            const double rise = 1.5 + 2.5 * u01(rng);
            add_house(mesh_, f, zmin - 1, ground + h, rise, var);
            max_height_ = std::max(max_height_, ground + h + rise);
            if (u01(rng) < 0.3) {  // damage-like clutter: a few rubble blocks beside the house
              const int pieces = 2 + int(u01(rng) * 5);
              for (int k = 0; k < pieces; ++k) {
                const Eigen::Vector2d q = world_pt(g1x + 0.5 + 2 * u01(rng), g0y + (g1y - g0y) * u01(rng));
                const double s = 0.4 + 1.2 * u01(rng), a = u01(rng) * M_PI;
                const Eigen::Vector2d e1(std::cos(a) * s, std::sin(a) * s), e2(-std::sin(a) * s, std::cos(a) * s);
                const double gz = terrain_height(q.x(), q.y());
                add_box(mesh_, {q - e1 - e2, q + e1 - e2, q + e1 + e2, q - e1 + e2}, gz - 0.3, gz + 0.3 + s * u01(rng),
                        object++);
              }
            }
            for (int t = 0; t < 2; ++t)  // garden trees in the lot's margin
              if (u01(rng) < preset_.tree_density) {
                const Eigen::Vector2d p = world_pt(bi * P + w + (i + (t ? 0.08 : 0.92)) * lx,
                                                   bj * P + w + (j + 0.5 + 0.4 * (u01(rng) - 0.5)) * ly);
                const double th = 5 + 7 * u01(rng);
                add_tree(mesh_, p.x(), p.y(), terrain_height(p.x(), p.y()), th, 1.2 + 1.5 * u01(rng), object++);
                max_height_ = std::max(max_height_, terrain_height(p.x(), p.y()) + th);
              }
          } else if (h > 60 && u01(rng) < 0.5) {  // stepped tower: two or three tiers
            const int tiers = 2 + int(u01(rng) * 2);
            double z = zmin - 1;
            std::vector<Eigen::Vector2d> cur = f;
            for (int t = 0; t < tiers; ++t) {
              const double top = ground + h * (t + 1) / tiers;
              add_box(mesh_, cur, z, top, var);
              z = top;
              for (auto& p : cur) p = c + (p - c) * 0.72;
            }
            max_height_ = std::max(max_height_, ground + h);
          } else {
            add_box(mesh_, f, zmin - 1, ground + h, var);
            max_height_ = std::max(max_height_, ground + h);
          }
        }
    }
  max_height_ = std::max(max_height_, preset_.relief_m);
}

}  // namespace skyreg::synth
