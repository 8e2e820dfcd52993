// Reciprocal nearest neighbours of dense descriptors, and mast3r-pnp on synth urban views through the
// oracle descriptor backbone (codes of each pixel's true 3D point, with noise).
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <random>

#include "skyreg/eval/protocol.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/match/descriptor_matching.hpp"
#include "skyreg/pipeline/register.hpp"
#include "skyreg/recon/reference.hpp"
#include "skyreg/synth/generator.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {
// A smooth random field of unit descriptors over (w, h) pixels (a sum of random waves per channel):
// neighbours are alike, far pixels are not, as for a learned descriptor.
recon::DescriptorMap wave_field(int w, int h, int dim, int dx, int dy, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0, 1);
  std::vector<std::array<double, 4>> waves(size_t(dim) * 6);
  for (auto& wv : waves) wv = {g(rng) * 0.15, g(rng) * 0.15, std::uniform_real_distribution<double>(0, 6.3)(rng), 0};
  recon::DescriptorMap m;
  m.width = w, m.height = h, m.dim = dim;
  m.values.resize(size_t(w) * h * dim);
  for (int j = 0; j < h; ++j)
    for (int i = 0; i < w; ++i) {
      float* v = m.values.data() + (size_t(j) * w + i) * dim;
      double n = 0;
      for (int k = 0; k < dim; ++k) {
        double s = 0;
        for (int q = 0; q < 6; ++q) {
          const auto& wv = waves[size_t(k) * 6 + q];
          s += std::cos(wv[0] * (i + dx) + wv[1] * (j + dy) + wv[2]);
        }
        v[k] = float(s);
        n += s * s;
      }
      for (int k = 0; k < dim; ++k) v[k] = float(v[k] / std::sqrt(n));
    }
  return m;
}
}  // namespace

TEST(ReciprocalMatches, FindTheShiftBetweenTwoMapsOfTheSameField) {
  // The query sees the field from (20, 12) on, the reference from (0, 0): query pixel (i, j) is
  // reference pixel (i + 20, j + 12); the reference's grid is twice as fine on the image.
  const recon::DescriptorMap q = wave_field(160, 120, 24, 20, 12, 5);
  recon::DescriptorMap r = wave_field(200, 160, 24, 0, 0, 5);
  r.step_x = r.step_y = 2;
  r.offset_x = r.offset_y = 0.5;
  const auto t0 = std::chrono::steady_clock::now();
  const match::Matches m = match::reciprocal_matches(q, r);
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_GT(m.query.size(), 150u);  // of the 19 x 14 grid, nearly all
  int exact = 0;
  for (size_t k = 0; k < m.query.size(); ++k) {
    const double ri = (m.ref[k].x - 0.5) / 2, rj = (m.ref[k].y - 0.5) / 2;
    exact += std::abs(ri - (m.query[k].x + 20)) < 1e-6 && std::abs(rj - (m.query[k].y + 12)) < 1e-6;
    EXPECT_LT(m.ratio[k], 1e-5);  // identical descriptors
  }
  EXPECT_EQ(exact, int(m.query.size()));
  std::printf("%zu reciprocal matches in %.3f s\n", m.query.size(), s);
  // Descriptors of two sizes cannot be compared.
  EXPECT_FALSE(test::error_of([&] { match::reciprocal_matches(q, wave_field(50, 40, 16, 0, 0, 1)); }).empty());
}

TEST(Mast3rPnp, RegistersUrbanViewsFromOracleDescriptorMatches) {
  const fs::path dir = test::scratch_dir("mast3r_pnp");
  synth::SynthOptions o;
  o.preset = "urban";
  o.scenes = 1;
  o.views = 2;
  o.seed = 20261220;  // made after the method was written
  o.out = dir.string();
  o.progress = false;
  synth::run_synth(o);
  const fs::path sc = dir / "scene_000";
  const recon::GeoReference ref = recon::load_tile_reference((sc / "reference/tile.tif").string(),
                                                             (sc / "reference/dsm.tif").string(), geo::EarthModel::sphere());
  pipeline::RegisterOptions ro;
  ro.method = "mast3r-pnp";
  ro.backbone = "oracle-desc:noise=0.3";
  for (int v = 0; v < 2; ++v) {
    const std::string q = (sc / "queries" / ("query_00" + std::to_string(v))).string();
    const io::EvalNpz gt = io::read_eval_npz(q + ".npz");
    const pipeline::RegisterResult r = pipeline::register_query(io::read_image_bgr(q + ".png"), ref, &gt.gps, ro);
    ASSERT_TRUE(r.ok) << "view " << v << ": " << r.failure;
    const double ge = eval::evaluate_dense(gt.gps, r.latlon).median_m;
    std::printf("view %d: %d descriptor matches (%.3f s), %d inliers, GE %.2f m, %.1f s\n", v,
                r.summary.at("descriptor_matches").get<int>(), r.summary.at("timings").at("reciprocal_nn_s").get<double>(),
                r.summary.at("inliers").get<int>(), ge,
                r.summary.at("timings").at("total_s").get<double>());
    EXPECT_GT(r.summary.at("descriptor_matches").get<int>(), 1000);
    EXPECT_LT(ge, 2.0) << "view " << v;
  }
  // A backbone without descriptors is refused by name.
  ro.backbone = "oracle";
  const std::string q0 = (sc / "queries" / "query_000").string();
  const io::EvalNpz gt = io::read_eval_npz(q0 + ".npz");
  const pipeline::RegisterResult bad = pipeline::register_query(io::read_image_bgr(q0 + ".png"), ref, &gt.gps, ro);
  EXPECT_FALSE(bad.ok);
  EXPECT_NE(bad.failure.find("needs a backbone with descriptors"), std::string::npos) << bad.failure;
}
