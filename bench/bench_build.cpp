// Google Benchmark: the dataset builder on an airborne-LiDAR-like survey of a synthetic urban scene
// (1.2 M returns on a 1 m grid over 1.1 km, written as a UTM LAS file). The figures: one
// 1920x1080 depth map against a 300k-point mesh (rays per second), and the surface build per tile
// (LAS streaming + subsample to 300k + PROJ + CGAL Delaunay + Embree BVH).
#include <benchmark/benchmark.h>

#include <cstdio>
#include <filesystem>
#include <random>

#include "skyreg/dataset/builder.hpp"
#include "skyreg/dataset/las.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/synth/cameras.hpp"
#include "skyreg/synth/render.hpp"

using namespace skyreg;

namespace {
struct Setup {
  synth::World world{synth::preset_by_name("urban"), 3, synth::locations()[0]};
  synth::Renderer renderer{world, geo::EarthModel::sphere()};
  std::string las_path;
  dataset::LasInfo las;
  dataset::GeoBox tile;
  dataset::SurfaceMesh surface;
  std::unique_ptr<raycast::Scene> scene;
  camera::PinholeCamera cam;

  Setup() {
    // First returns of vertical rays every metre, as EPSG:32616 coordinates.
    const double half = world.half_extent_m() - 1, top = world.location().ground_alt_m + world.max_height_m() + 100;
    std::vector<double> lon, lat, alt;
    for (double x = -half; x <= half; x += 1.0)
      for (double y = -half; y <= half; y += 1.0) {
        const raycast::Hit h = renderer.scene().intersect({x, y, top}, {0, 0, -1});
        if (!h.hit) continue;
        const geo::Geodetic g = renderer.frame().enu_to_geodetic(h.point);
        lat.push_back(g.lat_deg);
        lon.push_back(g.lon_deg);
        alt.push_back(g.alt_m);
      }
    geo::CrsTransform("EPSG:4326", "EPSG:32616").forward(lon.size(), lon.data(), lat.data(), nullptr);
    std::vector<dataset::LasPoint> pts(lon.size());
    for (size_t i = 0; i < pts.size(); ++i) {
      pts[i].x = lon[i];
      pts[i].y = lat[i];
      pts[i].z = alt[i];
    }
    las_path = (std::filesystem::temp_directory_path() / "skyreg_bench_build.las").string();
    dataset::LasWriteOptions o;
    o.crs = "EPSG:32616";
    dataset::write_las(las_path, pts, o);
    las = dataset::read_las_info(las_path);
    // The reference tile is the scene's central 500 m; the surface takes 250 m around it.
    const geo::Geodetic sw = renderer.frame().enu_to_geodetic({-250, -250, 0}), ne = renderer.frame().enu_to_geodetic({250, 250, 0});
    tile = {sw.lat_deg, sw.lon_deg, ne.lat_deg, ne.lon_deg};
    surface = build();
    scene = std::make_unique<raycast::Scene>(surface.mesh);
    std::mt19937_64 rng(3);
    const synth::Pose p = synth::urban_drone_pose(world, renderer.scene(), rng);
    Eigen::Matrix3d K;
    K << 1286.56, 0, 959.5, 0, 1286.56, 539.5, 0, 0, 1;
    cam = renderer.camera_from_enu(p.center, p.cam_to_enu, K, 1920, 1080);
    std::printf("survey: %zu returns; surface: %zu points, %zu triangles\n", pts.size(), surface.used_points,
                surface.mesh.triangle_count());
  }
  dataset::SurfaceMesh build() const {
    dataset::SurfaceOptions so;
    so.max_points = 300000;
    return dataset::region_surface({las}, tile.expanded(250), geo::EarthModel::sphere(), so);
  }
  ~Setup() { std::filesystem::remove(las_path); }
};
Setup& setup() {
  static Setup s;
  return s;
}
}  // namespace

static void BM_TileSurfaceFromLas(benchmark::State& s) {
  Setup& st = setup();
  for (auto _ : s) {
    const dataset::SurfaceMesh m = st.build();
    const raycast::Scene scene(m.mesh);
    benchmark::DoNotOptimize(scene.triangle_count());
  }
  s.counters["points"] = double(st.surface.used_points);
}
BENCHMARK(BM_TileSurfaceFromLas)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3);

static void BM_DepthMap1920x1080(benchmark::State& s) {
  Setup& st = setup();
  const int threads = int(s.range(0));
  size_t hits = 0;
  for (auto _ : s) hits = dataset::cast_view(st.surface, *st.scene, st.cam, geo::EarthModel::sphere(), threads).hits;
  s.counters["rays_per_s"] = benchmark::Counter(1920.0 * 1080.0 * double(s.iterations()), benchmark::Counter::kIsRate);
  s.counters["hit_share"] = double(hits) / (1920.0 * 1080.0);
}
BENCHMARK(BM_DepthMap1920x1080)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime()->MinTime(3);

static void BM_ReferenceDsm500m(benchmark::State& s) {
  Setup& st = setup();
  dataset::GeographicTile grid;
  grid.bgr = cv::Mat(500, 500, CV_8UC3);
  grid.geotransform = {st.tile.lon_min, (st.tile.lon_max - st.tile.lon_min) / 500, 0, st.tile.lat_max, 0,
                       -(st.tile.lat_max - st.tile.lat_min) / 500};
  for (auto _ : s) benchmark::DoNotOptimize(dataset::cast_dsm(st.surface, *st.scene, grid, geo::EarthModel::sphere()));
  s.counters["rays_per_s"] = benchmark::Counter(250000.0 * double(s.iterations()), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ReferenceDsm500m)->Unit(benchmark::kMillisecond)->UseRealTime();

// What a query costs beyond its rays: its eval NPZ, deflated as synth writes them (1) or stored (0).
static void BM_QueryFiles1920x1080(benchmark::State& s) {
  Setup& st = setup();
  const dataset::DepthView v = dataset::cast_view(st.surface, *st.scene, st.cam, geo::EarthModel::sphere());
  io::EvalNpz e;
  e.gps = v.gps;
  e.K = st.cam.K;
  e.cam2world = st.cam.cam2world;
  const std::string npz = (std::filesystem::temp_directory_path() / "skyreg_bench_query.npz").string();
  for (auto _ : s) io::write_eval_npz(npz, e, s.range(0) != 0, &v.depth);
  s.counters["MB"] = double(std::filesystem::file_size(npz)) / 1e6;
  std::filesystem::remove(npz);
}
BENCHMARK(BM_QueryFiles1920x1080)->Arg(1)->Arg(0)->Unit(benchmark::kMillisecond)->UseRealTime();

// Reading points: the real Haystack Rock survey (21932 points) and a layered LAS 1.4 file with RGB and
// extra bytes (2500 points), stored (Arg 0) and LASzip-compressed (Arg 1), from tests/data.
static void BM_ReadPoints(benchmark::State& s) {
  const std::string stem = std::string(SKYREG_TEST_DATA) + (s.range(1) ? "/lidar/laz/f7_extra" : "/lidar/Haystack_Rock");
  const std::string path = stem + (s.range(0) ? ".laz" : ".las");
  size_t points = 0;
  for (auto _ : s) {
    dataset::LasReader r(path);
    std::vector<dataset::LasPoint> chunk;
    while (size_t n = r.read(chunk)) points += n;
    benchmark::DoNotOptimize(chunk.data());
  }
  s.counters["points/s"] = benchmark::Counter(double(points), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ReadPoints)->ArgsProduct({{0, 1}, {0, 1}})->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
