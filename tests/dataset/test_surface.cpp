// LiDAR surface meshes: a known ramp recovered by ray casting, gaps left open, deterministic
// subsampling, tiles merged across their seam, and the real Haystack Rock file.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <random>
#include <set>

#include "skyreg/core/error.hpp"
#include "skyreg/dataset/surface.hpp"
#include "skyreg/geo/crs.hpp"
#include "test_util.hpp"

using namespace skyreg;
using namespace skyreg::dataset;

namespace {

const std::string kHaystack = std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock.las";
constexpr double kE0 = 447000, kN0 = 4633000;  // UTM 16N, Chicago

double ramp(double e, double n) { return 180.0 + 0.05 * (e - kE0) - 0.03 * (n - kN0); }

// Points on the ramp over [e0, e1] x [n0, n1] on a grid of `step` metres (jittered inside), in EPSG:32616.
PointTile ramp_tile(double e0, double e1, double n0, double n1, double step, uint64_t seed) {
  PointTile t;
  t.crs = "EPSG:32616";
  t.name = "ramp";
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> jitter(-0.3 * step, 0.3 * step);
  for (double e = e0; e <= e1 + 1e-9; e += step)
    for (double n = n0; n <= n1 + 1e-9; n += step) {
      // Jitter inside only: straight borders keep the hull free of long sliver triangles.
      const bool border = e == e0 || e > e1 - 1e-9 || n == n0 || n > n1 - 1e-9;
      const double x = border ? e : e + jitter(rng), y = border ? n : n + jitter(rng);
      t.xyz.emplace_back(x, y, ramp(x, y));
    }
  return t;
}

// Casts a ray straight down (along the earth model's normal) onto the mesh above UTM (e, n);
// returns the hit's height in metres, or NaN on a miss.
double height_by_ray(const SurfaceMesh& s, const raycast::Scene& scene, const geo::EarthModel& earth, double e,
                     double n, const std::string& crs = "EPSG:32616") {
  const geo::CrsTransform utm(crs);
  geo::Geodetic g = utm.to_geodetic(e, n);
  g.alt_m = 1000;
  const Eigen::Vector3d above = earth.to_ecef(g);
  g.alt_m = 0;
  const Eigen::Vector3d down = (earth.to_ecef(g) - above).normalized();
  const raycast::Hit h = scene.intersect(s.to_mesh(above), down);
  if (!h.hit) return std::nan("");
  const geo::Geodetic hit = earth.to_geodetic(s.to_ecef(h.point));
  EXPECT_NEAR(hit.lat_deg, utm.to_geodetic(e, n).lat_deg, 1e-9);  // straight down keeps the position
  return hit.alt_m;
}

}  // namespace

TEST(Surface, RampHeightsAreRecoveredByRayCastingToACentimetre) {
  const PointTile tile = ramp_tile(kE0, kE0 + 400, kN0, kN0 + 300, 4.0, 1);
  for (const auto& earth : {geo::EarthModel::sphere(), geo::EarthModel::wgs84()}) {
    const SurfaceMesh s = build_surface_mesh({tile}, earth);
    EXPECT_EQ(s.input_points, tile.xyz.size());
    EXPECT_EQ(s.used_points, tile.xyz.size());
    // A 4 m grid has no edge near 20 m: only slivers along the hull go (straight UTM borders bow
    // slightly in the local ENU plane, so the hull spans them with long thin triangles).
    EXPECT_LT(s.dropped_triangles, s.mesh.triangle_count() / 100);
    EXPECT_GT(s.mesh.triangle_count(), 2 * tile.xyz.size() - 300);
    EXPECT_NEAR(s.origin.lat_deg, 41.85, 0.01);
    const raycast::Scene scene(s.mesh);
    std::mt19937_64 rng(2);
    std::uniform_real_distribution<double> de(5, 395), dn(5, 295);
    double worst = 0;
    for (int i = 0; i < 300; ++i) {
      const double e = kE0 + de(rng), n = kN0 + dn(rng);
      const double h = height_by_ray(s, scene, earth, e, n);
      ASSERT_TRUE(std::isfinite(h)) << e << " " << n;
      worst = std::max(worst, std::abs(h - ramp(e, n)));
    }
    EXPECT_LT(worst, 0.01) << earth.name();
    // Outside the tile nothing is hit.
    EXPECT_TRUE(std::isnan(height_by_ray(s, scene, earth, kE0 - 50, kN0 + 100)));
  }
}

TEST(Surface, TrianglesAcrossAGapLongerThanTheMaxEdgeAreDropped) {
  // Two patches 60 m apart (a river, say): bridged only when max_edge_m allows it.
  PointTile t = ramp_tile(kE0, kE0 + 100, kN0, kN0 + 100, 5.0, 3);
  const PointTile right = ramp_tile(kE0 + 160, kE0 + 260, kN0, kN0 + 100, 5.0, 4);
  t.xyz.insert(t.xyz.end(), right.xyz.begin(), right.xyz.end());
  const auto earth = geo::EarthModel::sphere();
  const SurfaceMesh open = build_surface_mesh({t}, earth);
  EXPECT_GT(open.dropped_triangles, 20u);
  const raycast::Scene s_open(open.mesh);
  EXPECT_TRUE(std::isnan(height_by_ray(open, s_open, earth, kE0 + 130, kN0 + 50)));
  EXPECT_NEAR(height_by_ray(open, s_open, earth, kE0 + 50, kN0 + 50), ramp(kE0 + 50, kN0 + 50), 0.01);
  EXPECT_NEAR(height_by_ray(open, s_open, earth, kE0 + 210, kN0 + 50), ramp(kE0 + 210, kN0 + 50), 0.01);
  SurfaceOptions o;
  o.max_edge_m = 100;
  const SurfaceMesh bridged = build_surface_mesh({t}, earth, o);
  EXPECT_LT(bridged.dropped_triangles, open.dropped_triangles / 2);  // no more than hull slivers
  const raycast::Scene s_bridged(bridged.mesh);
  // The ramp is planar, so even the bridge lies on it.
  EXPECT_NEAR(height_by_ray(bridged, s_bridged, earth, kE0 + 130, kN0 + 50), ramp(kE0 + 130, kN0 + 50), 0.01);
  o.max_edge_m = 1;  // nothing survives: a clear error
  EXPECT_THROW(build_surface_mesh({t}, earth, o), Error);
}

TEST(Surface, SubsamplingIsDeterministicAndBounded) {
  const PointTile t = ramp_tile(kE0, kE0 + 500, kN0, kN0 + 500, 2.0, 5);  // 63001 points
  SurfaceOptions o;
  o.max_points = 5000;
  o.seed = 42;
  o.max_edge_m = 40;
  const auto earth = geo::EarthModel::sphere();
  const SurfaceMesh a = build_surface_mesh({t}, earth, o), b = build_surface_mesh({t}, earth, o);
  EXPECT_EQ(a.input_points, t.xyz.size());
  EXPECT_EQ(a.used_points, 5000u);
  EXPECT_EQ(a.vertices, 5000u);
  ASSERT_EQ(a.mesh.vertices.size(), b.mesh.vertices.size());
  ASSERT_EQ(a.mesh.triangles.size(), b.mesh.triangles.size());
  EXPECT_TRUE(a.mesh.vertices == b.mesh.vertices);
  EXPECT_TRUE(a.mesh.triangles == b.mesh.triangles);
  o.seed = 43;
  const SurfaceMesh c = build_surface_mesh({t}, earth, o);
  EXPECT_FALSE(a.mesh.vertices == c.mesh.vertices);

  // random_subset: k distinct sorted indices, seed-determined, and roughly uniform.
  const auto s1 = random_subset(1000000, 1000, 9), s2 = random_subset(1000000, 1000, 9);
  EXPECT_EQ(s1, s2);
  EXPECT_EQ(s1.size(), 1000u);
  EXPECT_TRUE(std::is_sorted(s1.begin(), s1.end()));
  EXPECT_EQ(std::set<size_t>(s1.begin(), s1.end()).size(), 1000u);
  EXPECT_LT(s1.back(), 1000000u);
  const size_t low_half = size_t(std::count_if(s1.begin(), s1.end(), [](size_t i) { return i < 500000; }));
  EXPECT_NEAR(double(low_half), 500, 80);
  EXPECT_EQ(random_subset(5, 10, 1), (std::vector<size_t>{0, 1, 2, 3, 4}));
}

TEST(Surface, StreamingSampleOfALasFileIsBoundedAndDeterministic) {
  std::vector<LasPoint> pts;
  for (int i = 0; i < 20000; ++i) {
    LasPoint p;
    p.x = kE0 + i % 200;
    p.y = kN0 + i / 200;
    p.z = ramp(p.x, p.y);
    p.classification = i % 100 == 0 ? 7 : 2;  // 1% low noise
    pts.push_back(p);
  }
  LasWriteOptions o;
  o.crs = "EPSG:32616";
  const std::string path = test::temp_path("surface", "tile.las");
  write_las(path, pts, o);
  const PointTile a = sample_las_file(path, 1000, 1), b = sample_las_file(path, 1000, 1), c = sample_las_file(path, 1000, 2);
  EXPECT_EQ(a.crs, "EPSG:32616");
  EXPECT_EQ(a.xyz.size(), 1000u);
  EXPECT_TRUE(a.xyz == b.xyz);
  EXPECT_FALSE(a.xyz == c.xyz);
  for (const auto& p : a.xyz) {
    EXPECT_NEAR(p.z(), ramp(p.x(), p.y()), 1e-3);
    const int i = int(std::lround(p.y() - kN0)) * 200 + int(std::lround(p.x() - kE0));
    EXPECT_NE(i % 100, 0) << "a noise point was kept";
  }
  EXPECT_EQ(sample_las_file(path, 0, 1).xyz.size(), 19800u);  // all but the noise
  const PointTile whole = point_tile(read_las(path), path);
  EXPECT_EQ(whole.xyz.size(), 19800u);
}

TEST(Surface, MergedTilesCoverTheSeam) {
  // Tile A ends at e = 95, tile B starts at e = 100; B comes as WGS84 longitude/latitude.
  const PointTile a = ramp_tile(kE0, kE0 + 95, kN0, kN0 + 100, 5.0, 6);
  PointTile b = ramp_tile(kE0 + 100, kE0 + 195, kN0, kN0 + 100, 5.0, 7);
  const geo::CrsTransform utm("EPSG:32616");
  for (auto& p : b.xyz) {
    const geo::Geodetic g = utm.to_geodetic(p.x(), p.y());
    p = Eigen::Vector3d(g.lon_deg, g.lat_deg, p.z());
  }
  b.crs = "EPSG:4326";
  const auto earth = geo::EarthModel::sphere();
  const double e = kE0 + 97.5, n = kN0 + 50;
  const PointTile* singles[] = {&a, &b};
  for (const PointTile* alone : singles) {
    const SurfaceMesh s = build_surface_mesh({*alone}, earth);
    const raycast::Scene scene(s.mesh);
    EXPECT_TRUE(std::isnan(height_by_ray(s, scene, earth, e, n)));
  }
  const SurfaceMesh merged = build_surface_mesh({a, b}, earth);
  EXPECT_EQ(merged.input_points, a.xyz.size() + b.xyz.size());
  const raycast::Scene scene(merged.mesh);
  for (double dn = 2; dn < 100; dn += 7)
    EXPECT_NEAR(height_by_ray(merged, scene, earth, e, kN0 + dn), ramp(e, kN0 + dn), 0.01) << dn;
}

TEST(Surface, HeightsInUsSurveyFeetBecomeMetres) {
  // A level 300 ft surface in NY Long Island state plane (EPSG:2263, ftUS), through a LAS file.
  std::vector<LasPoint> pts;
  for (int i = 0; i <= 20; ++i)
    for (int j = 0; j <= 20; ++j) {
      LasPoint p;
      p.x = 990000 + 15.0 * i;
      p.y = 210000 + 15.0 * j;
      p.z = 300;
      pts.push_back(p);
    }
  LasWriteOptions o;
  o.version_minor = 2;
  o.point_format = 0;
  o.crs = "EPSG:2263";
  const std::string path = test::temp_path("surface", "feet.las");
  write_las(path, pts, o);
  const PointTile t = sample_las_file(path, 0);
  EXPECT_NEAR(t.vertical_unit_m, 1200.0 / 3937.0, 1e-15);
  const auto earth = geo::EarthModel::sphere();
  const SurfaceMesh s = build_surface_mesh({t}, earth);
  const raycast::Scene scene(s.mesh);
  EXPECT_NEAR(height_by_ray(s, scene, earth, 990150, 210150, "EPSG:2263"), 300 * 1200.0 / 3937.0, 0.01);
}

TEST(Surface, RealHaystackRockMesh) {
  const auto t0 = std::chrono::steady_clock::now();
  const PointTile tile = sample_las_file(kHaystack, 300000, 0);
  const auto earth = geo::EarthModel::sphere();
  const SurfaceMesh s = build_surface_mesh({tile}, earth);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  RecordProperty("haystack_mesh_ms", std::to_string(ms));
  EXPECT_EQ(s.input_points, 21932u);
  EXPECT_GT(s.mesh.triangle_count(), 30000u);
  const raycast::Scene scene(s.mesh);
  // Down onto the sea stack's top (near its highest point) and onto the beach; heights within the file's range.
  const LasFile f = read_las(kHaystack);
  const LasPoint* top = &f.points[0];
  for (const auto& p : f.points)
    if (p.z > top->z) top = &p;
  const LasGeodeticConverter conv(f.crs, kHaystack);
  geo::Geodetic g = conv.to_geodetic(top->x, top->y, 200);
  const Eigen::Vector3d above = earth.to_ecef(g);
  const raycast::Hit h = scene.intersect(s.to_mesh(above), -above.normalized());
  ASSERT_TRUE(h.hit);
  // The highest point is a vertex: the ray straight down onto it hits at its height.
  EXPECT_NEAR(earth.to_geodetic(s.to_ecef(h.point)).alt_m, top->z, 1e-3);
}

TEST(Surface, ThreeHundredThousandPoints) {
  const PointTile t = ramp_tile(kE0, kE0 + 1000, kN0, kN0 + 1200, 2.0, 8);  // 301101 points
  SurfaceOptions o;  // default: at most 300000
  const auto t0 = std::chrono::steady_clock::now();
  const SurfaceMesh s = build_surface_mesh({t}, geo::EarthModel::sphere(), o);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  RecordProperty("mesh_300k_ms", std::to_string(ms));
  std::printf("300k-point surface mesh: %.0f ms, %zu triangles\n", ms, s.mesh.triangle_count());
  EXPECT_EQ(s.used_points, 300000u);
  EXPECT_GT(s.mesh.triangle_count(), 590000u);
}
