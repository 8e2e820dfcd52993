// Google Benchmark: the synthetic renderer (rays per second on all cores) and the sizes the issue
// names: a 512x384 drone view with 4 samples per pixel, and a reference tile.
#include <benchmark/benchmark.h>

#include <random>

#include "skyreg/synth/cameras.hpp"
#include "skyreg/synth/render.hpp"

using namespace skyreg::synth;

namespace {
struct Setup {
  World world{preset_by_name("urban"), 3, locations()[0]};
  Renderer renderer{world, skyreg::geo::EarthModel::sphere()};
  skyreg::camera::PinholeCamera cam;
  Setup() {
    std::mt19937_64 rng(3);
    const Pose p = urban_drone_pose(world, renderer.scene(), rng);
    Eigen::Matrix3d K;
    K << 343.1, 0, 255.5, 0, 343.1, 191.5, 0, 0, 1;
    cam = renderer.camera_from_enu(p.center, p.cam_to_enu, K, 512, 384);
  }
};
Setup& setup() {
  static Setup s;
  return s;
}
}  // namespace

static void BM_WorldBuild(benchmark::State& s) {
  for (auto _ : s) {
    World w(preset_by_name("urban"), 3, locations()[0]);
    Renderer r(w, skyreg::geo::EarthModel::sphere());
    benchmark::DoNotOptimize(r.scene().triangle_count());
    s.counters["triangles"] = double(w.mesh().triangle_count());
  }
}
BENCHMARK(BM_WorldBuild)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_DroneView512x384(benchmark::State& s) {
  Setup& st = setup();
  const int spp_side = int(s.range(0));
  const uint64_t before = st.renderer.rays_cast();
  for (auto _ : s) benchmark::DoNotOptimize(st.renderer.render(st.cam, drone_lighting(1), spp_side));
  s.counters["rays_per_s"] = benchmark::Counter(double(st.renderer.rays_cast() - before), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_DroneView512x384)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_ReferenceTile500px(benchmark::State& s) {
  Setup& st = setup();
  const uint64_t before = st.renderer.rays_cast();
  for (auto _ : s) benchmark::DoNotOptimize(st.renderer.render_tile(500, satellite_lighting(1), 2));
  s.counters["rays_per_s"] = benchmark::Counter(double(st.renderer.rays_cast() - before), benchmark::Counter::kIsRate);
}
BENCHMARK(BM_ReferenceTile500px)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
