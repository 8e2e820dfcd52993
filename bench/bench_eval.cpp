// Google Benchmark: per-image cost of the protocol's pieces on a 1080x1920 frame.
#include <benchmark/benchmark.h>

#include <random>

#include "skyreg/core/memory.hpp"
#include "skyreg/eval/protocol.hpp"

using namespace skyreg;

namespace {
// As the CLI does: keep large arrays mapped between iterations (page faults are expensive here).
const bool kHeapTuned = (tune_heap_for_large_arrays(384), true);
io::LatLonMap frame(int rows, int cols, double noise_m, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0, noise_m / 111000.0);
  io::LatLonMap m;
  m.lat = Raster<double>(rows, cols);
  m.lon = Raster<double>(rows, cols);
  m.valid = Raster<uint8_t>(rows, cols, 1);
  for (int v = 0; v < rows; ++v)
    for (int u = 0; u < cols; ++u) {
      m.lat(v, u) = 41.85 + v * 1.5e-6 + n(rng);
      m.lon(v, u) = -87.66 + u * 2e-6 + n(rng);
    }
  return m;
}
const io::LatLonMap& gt() { static const auto m = frame(1080, 1920, 0, 1); return m; }
const io::LatLonMap& pred() { static const auto m = frame(1080, 1920, 20, 2); return m; }
const io::LatLonMap& pred_half() { static const auto m = frame(540, 960, 20, 3); return m; }
}  // namespace

static void BM_DenseSameSize(benchmark::State& s) {
  gt(), pred();  // build the frames outside the timed loop
  for (auto _ : s) benchmark::DoNotOptimize(eval::evaluate_dense(gt(), pred(), geo::kSkyRegEarthRadiusM, int(s.range(0))));
  s.SetItemsProcessed(int64_t(s.iterations()) * 1080 * 1920);
}
BENCHMARK(BM_DenseSameSize)->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_DenseResizePath(benchmark::State& s) {
  gt(), pred_half();
  for (auto _ : s) benchmark::DoNotOptimize(eval::evaluate_dense(gt(), pred_half(), geo::kSkyRegEarthRadiusM, 1));
}
BENCHMARK(BM_DenseResizePath)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_MedianGps(benchmark::State& s) {
  gt(), pred();
  for (auto _ : s) benchmark::DoNotOptimize(eval::evaluate_median_gps(gt(), pred()));
}
BENCHMARK(BM_MedianGps)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
