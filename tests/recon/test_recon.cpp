// Focal estimation against the reference implementation's values (tests/data/focal), and
// similarity fits with noise and outliers.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <random>

#include "skyreg/core/error.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/recon/focal.hpp"
#include "skyreg/recon/procrustes.hpp"

using namespace skyreg;
using namespace skyreg::recon;

namespace {
struct FocalCase {
  std::string name;
  int H, W;
  double true_focal, weiszfeld, median;
  Eigen::Vector2d pp;
  std::vector<float> pts;
};
std::vector<FocalCase> focal_cases() {
  io::SafetensorsReader r(std::string(SKYREG_TEST_DATA) + "/focal/focal_weiszfeld.safetensors");
  std::vector<FocalCase> out;
  for (const auto& c : nlohmann::json::parse(r.metadata().at("cases"))) {
    FocalCase f;
    f.name = c["name"];
    f.H = c["H"];
    f.W = c["W"];
    f.true_focal = c["true_focal"];
    f.weiszfeld = c["focal_weiszfeld"];
    f.median = c["focal_median"];
    f.pp = {c["pp"][0].get<double>(), c["pp"][1].get<double>()};
    f.pts = r.read(f.name + ".pts3d").to_f32();
    out.push_back(std::move(f));
  }
  return out;
}
}  // namespace

TEST(Focal, WeiszfeldAndMedianReproduceTheReference) {
  const auto cases = focal_cases();
  ASSERT_EQ(cases.size(), 4u);
  for (const auto& c : cases) {
    const PointMapView p{c.W, c.H, c.pts.data(), nullptr};
    EXPECT_NEAR(focal_weiszfeld(p, c.pp) / c.weiszfeld, 1.0, 1e-3) << c.name;
    EXPECT_NEAR(focal_median(p, c.pp) / c.median, 1.0, 1e-3) << c.name;
  }
}

TEST(Focal, RobustIsWithinTwoPercentEvenWhereTheReferenceCollapses) {
  for (const auto& c : focal_cases()) {
    const PointMapView p{c.W, c.H, c.pts.data(), nullptr};
    const FocalEstimate e = focal_robust(p, c.pp);
    std::printf("%s: true %.2f reference-weiszfeld %.4f ours %.4f | robust %.3f (%.3f%%)\n", c.name.c_str(), c.true_focal,
                c.weiszfeld, focal_weiszfeld(p, c.pp), e.focal, 100 * (e.focal / c.true_focal - 1));
    EXPECT_NEAR(e.focal / c.true_focal, 1.0, 0.02) << c.name << " robust " << e.focal;
    EXPECT_GT(e.inliers, e.used / 2) << c.name;
  }
  // case2 has 20% outliers: the reference's Weiszfeld estimate is 22.2 for a true focal of 420.
  const auto c2 = focal_cases()[2];
  EXPECT_LT(focal_weiszfeld({c2.W, c2.H, c2.pts.data(), nullptr}, c2.pp), 100.0);
}

TEST(Focal, ConfidenceZeroPixelsAreIgnoredAndEmptyMapsRefused) {
  const int W = 40, H = 30;
  const double f = 50;
  std::vector<float> pts(size_t(W) * H * 3), conf(size_t(W) * H, 1.0f);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const double z = 10 + 0.1 * u;
      float* q = &pts[3 * (size_t(v) * W + u)];
      q[0] = float((u - W / 2.0) * z / f);
      q[1] = float((v - H / 2.0) * z / f);
      q[2] = float(z);
      if ((u + v) % 3 == 0) {  // garbage points, but with zero confidence
        q[0] *= 3;
        conf[size_t(v) * W + u] = 0;
      }
    }
  const FocalEstimate e = focal_robust({W, H, pts.data(), conf.data()}, {W / 2.0, H / 2.0});
  EXPECT_NEAR(e.focal, f, 1e-3);
  EXPECT_THROW(focal_robust({0, 0, nullptr, nullptr}, {0, 0}), Error);
}

// MASt3R's confidences are >= 1 and low where its points are wrong. With 60% of the pixels wrong
// (more than any unweighted median can take) but at confidence 1 against 5 for the right ones, the
// confidence-weighted start and scale find the true focal; unweighted, the estimate is lost.
TEST(Focal, ConfidentPixelsDecideEvenWhenTheUnconfidentAreTheMajority) {
  const int W = 64, H = 48;
  const double f = 300;
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> depth(20, 25), coin(0, 1);
  std::normal_distribution<double> junk(0, 10);
  std::vector<float> pts(size_t(W) * H * 3), conf(size_t(W) * H, 5.0f);
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      float* q = &pts[3 * (size_t(v) * W + u)];
      const double z = depth(rng);
      q[0] = float((u - W / 2.0) * z / f);
      q[1] = float((v - H / 2.0) * z / f);
      q[2] = float(z);
      if (coin(rng) < 0.6) {
        q[0] = float(junk(rng));
        q[1] = float(junk(rng));
        q[2] = float(25 + junk(rng));
        conf[size_t(v) * W + u] = 1.0f;
      }
    }
  const FocalEstimate weighted = focal_robust({W, H, pts.data(), conf.data()}, {W / 2.0, H / 2.0});
  EXPECT_NEAR(weighted.focal / f, 1.0, 0.02) << weighted.focal;
  const FocalEstimate unweighted = focal_robust({W, H, pts.data(), nullptr}, {W / 2.0, H / 2.0});
  EXPECT_GT(std::abs(unweighted.focal / f - 1), 0.2) << unweighted.focal;
}

TEST(Procrustes, RecoversAKnownSimilarityWithWeightsAndOutliers) {
  std::mt19937_64 rng(9);
  std::normal_distribution<double> g(0, 1), noise(0, 0.01);
  Similarity truth;
  truth.scale = 37.5;
  truth.R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, -2, 0.5).normalized()).toRotationMatrix();
  truth.t = {6.3e5, -4.7e6, 4.2e6};
  std::vector<Eigen::Vector3d> src, dst;
  for (int i = 0; i < 3000; ++i) {
    src.emplace_back(g(rng), g(rng), 2 + g(rng));
    dst.push_back(truth.apply(src.back()) + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)));
  }
  const Similarity plain = umeyama(src, dst);
  EXPECT_NEAR(plain.scale, truth.scale, 1e-3);
  EXPECT_LT((plain.R - truth.R).norm(), 1e-4);
  // 30% gross outliers: the plain fit is pulled away, the robust one is not.
  std::vector<Eigen::Vector3d> bad = dst;
  for (size_t i = 0; i < bad.size(); i += 3) bad[i] += Eigen::Vector3d(g(rng), g(rng), g(rng)) * 200;
  const RobustSimilarity r = umeyama_robust(src, bad);
  EXPECT_NEAR(r.sim.scale, truth.scale, 0.01);
  EXPECT_LT((r.sim.R - truth.R).norm(), 1e-3);
  EXPECT_LT((r.sim.t - truth.t).norm(), 0.1);
  EXPECT_LT(r.inlier_rms, 0.05);
  size_t flagged = 0;
  for (size_t i = 0; i < bad.size(); i += 3) flagged += !r.inlier[i];
  EXPECT_GT(flagged, 990u);
  const Similarity naive = umeyama(src, bad);
  EXPECT_GT(std::abs(naive.scale - truth.scale) + (naive.t - truth.t).norm(), 1.0);
  // Weights: a point set where only the weighted half is consistent.
  std::vector<double> w(src.size(), 1.0);
  for (size_t i = 0; i < bad.size(); i += 3) w[i] = 0.0;
  const Similarity weighted = umeyama(src, bad, w);
  EXPECT_NEAR(weighted.scale, truth.scale, 1e-3);
  // Proper rotations only, and enough points.
  EXPECT_NEAR(r.sim.R.determinant(), 1.0, 1e-9);
  EXPECT_THROW(umeyama({src[0], src[1]}, {dst[0], dst[1]}), Error);
}
