#include "skyreg/dataset/surface.hpp"

#include <CGAL/Delaunay_triangulation_2.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Projection_traits_xy_3.h>
#include <CGAL/Triangulation_vertex_base_with_info_2.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <unordered_set>

#include "skyreg/core/error.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/geo/enu.hpp"

namespace skyreg::dataset {

namespace {

using Kernel = CGAL::Exact_predicates_inexact_constructions_kernel;
using Traits = CGAL::Projection_traits_xy_3<Kernel>;  // Delaunay on (x, y), z carried along
using VertexBase = CGAL::Triangulation_vertex_base_with_info_2<uint32_t, Traits>;
using Tds = CGAL::Triangulation_data_structure_2<VertexBase>;
using Delaunay = CGAL::Delaunay_triangulation_2<Traits, Tds>;

// SplitMix64: tiny, and the same sequence everywhere (std:: distributions are implementation-defined).
struct Rng {
  uint64_t s;
  uint64_t next() {
    uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  uint64_t below(uint64_t m) {  // uniform in [0, m), m > 0, without modulo bias
    const uint64_t threshold = (0 - m) % m;
    for (;;) {
      const uint64_t r = next();
      if (r >= threshold) return r % m;
    }
  }
};

void check_crs(const PointTile& t) {
  if (t.crs.empty()) fail(t.name.empty() ? "point tile" : t.name, "no CRS for the points");
}

}  // namespace

bool PointFilter::inside(const LasPoint& p) const {
  return p.x >= x_min && p.x <= x_max && p.y >= y_min && p.y <= y_max;
}

bool PointFilter::keeps(const LasPoint& p) const {
  if (drop_withheld && (p.flags & LasPoint::kWithheld)) return false;
  if (!inside(p)) return false;
  return std::find(drop_classes.begin(), drop_classes.end(), p.classification) == drop_classes.end();
}

std::vector<size_t> random_subset(size_t n, size_t k, uint64_t seed) {
  std::vector<size_t> out;
  if (k >= n) {
    out.resize(n);
    for (size_t i = 0; i < n; ++i) out[i] = i;
    return out;
  }
  // Floyd's algorithm: k draws, O(k) memory, every k-subset equally likely.
  Rng rng{seed};
  std::unordered_set<size_t> chosen;
  chosen.reserve(k * 2);
  for (size_t j = n - k; j < n; ++j) {
    const size_t t = size_t(rng.below(uint64_t(j) + 1));
    chosen.insert(chosen.count(t) ? j : t);
  }
  out.assign(chosen.begin(), chosen.end());
  std::sort(out.begin(), out.end());  // the hash set's order is not part of the result
  return out;
}

PointTile point_tile(const LasFile& las, const std::string& name, const PointFilter& filter,
                     const std::string& crs_if_none) {
  PointTile t;
  t.name = name;
  const LasCrs crs = resolve_las_crs(las.crs, crs_if_none);
  t.crs = crs.horizontal;
  if (t.crs.empty())
    fail(name, "LAS file has no usable CRS" + (crs.note.empty() ? std::string() : ": " + crs.note));
  t.vertical_unit_m = crs.vertical_unit_m;
  t.xyz.reserve(las.points.size());
  for (const auto& p : las.points)
    if (filter.keeps(p)) t.xyz.emplace_back(p.x, p.y, p.z);
  return t;
}

PointTile sample_las_file(const std::string& path, size_t max_points, uint64_t seed, const PointFilter& filter,
                          const std::string& crs_if_none) {
  return std::move(sample_las_files({{path, filter, crs_if_none}}, max_points, seed)[0]);
}

std::vector<PointTile> sample_las_files(const std::vector<LasSource>& sources, size_t max_points, uint64_t seed) {
  std::vector<PointTile> tiles(sources.size());
  if (max_points == 0) max_points = std::numeric_limits<size_t>::max();
  struct Kept {
    uint32_t source;
    Eigen::Vector3d xyz;
  };
  std::vector<Kept> reservoir;
  Rng rng{seed};
  uint64_t seen = 0;  // points that passed their filter so far, over all files
  std::vector<LasPoint> chunk;
  for (size_t s = 0; s < sources.size(); ++s) {
    const LasSource& src = sources[s];
    LasReader reader(src.path);
    PointTile& t = tiles[s];
    t.name = src.path;
    const LasCrs crs = resolve_las_crs(reader.crs(), src.crs_if_none, src.z_unit_m, src.crs_force);
    t.crs = crs.horizontal;
    if (t.crs.empty())
      fail(src.path, "LAS file has no usable CRS" + (crs.note.empty() ? std::string() : ": " + crs.note));
    t.vertical_unit_m = crs.vertical_unit_m;
    if (s == 0) reservoir.reserve(size_t(std::min<uint64_t>(max_points, reader.header().point_count)));
    while (reader.read(chunk, 1u << 16)) {
      for (const auto& p : chunk) {
        if (!src.filter.keeps(p)) {
          t.dropped += src.filter.inside(p);
          continue;
        }
        const Kept k{uint32_t(s), Eigen::Vector3d(p.x, p.y, p.z)};
        if (reservoir.size() < max_points) {
          reservoir.push_back(k);
        } else {  // reservoir sampling (Algorithm R): each point kept with probability max_points / seen
          const uint64_t j = rng.below(seen + 1);
          if (j < max_points) reservoir[size_t(j)] = k;
        }
        ++seen;
      }
    }
  }
  for (const Kept& k : reservoir) tiles[k.source].xyz.push_back(k.xyz);
  return tiles;
}

SurfaceMesh build_surface_mesh(const std::vector<PointTile>& tiles, const geo::EarthModel& earth,
                               const SurfaceOptions& options) {
  if (!(options.max_edge_m > 0)) fail("surface: max_edge_m must be positive");
  SurfaceMesh out;
  for (const auto& t : tiles) out.input_points += t.xyz.size();
  if (out.input_points == 0) fail("surface: no LiDAR points to build a surface from");
  if (out.input_points > std::numeric_limits<uint32_t>::max()) fail("surface: more than 2^32 points; subsample first");
  const size_t keep = options.max_points ? std::min(options.max_points, out.input_points) : out.input_points;
  const std::vector<size_t> selected = random_subset(out.input_points, keep, options.seed);

  // Selected points -> geodetic (each tile through its CRS) -> ECEF on the earth model.
  std::vector<double> lat, lon, alt;
  lat.reserve(selected.size());
  lon.reserve(selected.size());
  alt.reserve(selected.size());
  size_t next = 0, base = 0;
  for (const auto& t : tiles) {
    const size_t begin = lon.size();
    for (; next < selected.size() && selected[next] < base + t.xyz.size(); ++next) {
      const Eigen::Vector3d& p = t.xyz[selected[next] - base];
      lon.push_back(p.x());
      lat.push_back(p.y());
      alt.push_back(p.z() * t.vertical_unit_m);
    }
    base += t.xyz.size();
    if (lon.size() == begin) continue;
    check_crs(t);
    try {
      const geo::CrsTransform tr(t.crs, "EPSG:4326");
      tr.forward(lon.size() - begin, lon.data() + begin, lat.data() + begin, nullptr);  // x, y -> lon, lat
    } catch (const Error& e) {
      fail(t.name.empty() ? "point tile" : t.name, e.what());
    }
  }
  const size_t n = lon.size();
  std::vector<double> ecef(3 * n);
  earth.to_ecef(n, lat.data(), lon.data(), alt.data(), ecef.data(), options.threads);

  // A local east-north-up frame at the points' centre: metric, level, and small numbers for CGAL.
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  size_t finite = 0;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d p(ecef[3 * i], ecef[3 * i + 1], ecef[3 * i + 2]);
    if (p.allFinite()) {
      centre += p;
      ++finite;
    }
  }
  if (finite == 0) fail("surface: no point could be converted to geodetic coordinates");
  out.origin = earth.to_geodetic(centre / double(finite));
  const geo::EnuFrame frame(out.origin, earth);
  out.origin_ecef = frame.origin_ecef();
  const Eigen::Matrix3d to_enu = frame.enu_to_ecef_rotation().transpose();

  std::vector<std::pair<Kernel::Point_3, uint32_t>> enu;
  enu.reserve(finite);
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d p(ecef[3 * i], ecef[3 * i + 1], ecef[3 * i + 2]);
    if (!p.allFinite()) continue;
    const Eigen::Vector3d e = to_enu * (p - out.origin_ecef);
    enu.emplace_back(Kernel::Point_3(e.x(), e.y(), e.z()), uint32_t(i));
  }
  out.used_points = enu.size();

  Delaunay dt;
  dt.insert(enu.begin(), enu.end());  // spatially sorted insertion; equal (x, y) become one vertex
  out.vertices = dt.number_of_vertices();

  const double max_edge2 = options.max_edge_m * options.max_edge_m;
  auto horizontal2 = [](const Kernel::Point_3& a, const Kernel::Point_3& b) {
    const double dx = a.x() - b.x(), dy = a.y() - b.y();
    return dx * dx + dy * dy;
  };
  std::vector<uint32_t> mesh_id(n, std::numeric_limits<uint32_t>::max());
  auto vertex = [&](Delaunay::Vertex_handle v) {
    const uint32_t i = v->info();
    if (mesh_id[i] == std::numeric_limits<uint32_t>::max()) {
      const Eigen::Vector3d p(ecef[3 * i], ecef[3 * i + 1], ecef[3 * i + 2]);
      mesh_id[i] = out.mesh.add_vertex((p - out.origin_ecef).cast<float>());
    }
    return mesh_id[i];
  };
  for (auto f : dt.finite_face_handles()) {
    const auto &a = f->vertex(0)->point(), &b = f->vertex(1)->point(), &c = f->vertex(2)->point();
    if (horizontal2(a, b) > max_edge2 || horizontal2(b, c) > max_edge2 || horizontal2(c, a) > max_edge2) {
      ++out.dropped_triangles;
      continue;
    }
    // CGAL's faces run counterclockwise seen from +z (up), so normals face the sky.
    const uint32_t ia = vertex(f->vertex(0)), ib = vertex(f->vertex(1)), ic = vertex(f->vertex(2));
    out.mesh.add_triangle(ia, ib, ic, 0);
  }
  if (out.mesh.triangles.empty())
    fail("surface: no triangle left (" + std::to_string(out.vertices) + " distinct positions, " +
         std::to_string(out.dropped_triangles) + " triangles with an edge over " + std::to_string(options.max_edge_m) +
         " m)");
  return out;
}

}  // namespace skyreg::dataset
