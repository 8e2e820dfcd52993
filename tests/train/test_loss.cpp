// The confidence-weighted regression loss and the learning-rate schedule, against hand values.
#include <gtest/gtest.h>

#include <cmath>

#include "skyreg/core/error.hpp"
#include "skyreg/train/trainer.hpp"

using namespace skyreg;
using torch::Tensor;

namespace {
struct Case {
  Tensor p1, c1, g1, v1, p2, c2, g2, v2;
};
// One sample; view 1 is 1x2 pixels, view 2 is 1x2 pixels of which the second is invalid.
Case small_case() {
  Case c;
  c.g1 = torch::tensor({1.0f, 0.0f, 2.0f, 0.0f, 3.0f, 4.0f}).view({1, 1, 2, 3});
  c.g2 = torch::tensor({0.0f, 0.0f, 5.0f, 9.0f, 9.0f, 9.0f}).view({1, 1, 2, 3});
  c.v1 = torch::tensor({true, true}).view({1, 1, 2});
  c.v2 = torch::tensor({true, false}).view({1, 1, 2});
  c.p1 = c.g1.clone();
  c.p2 = c.g2.clone();
  c.c1 = torch::ones({1, 1, 2});
  c.c2 = torch::ones({1, 1, 2});
  return c;
}
double loss(const Case& c, double alpha, const std::string& norm) {
  return train::confidence_loss(c.p1, c.c1, c.g1, c.v1, c.p2, c.c2, c.g2, c.v2, alpha, norm).loss.item<double>();
}
}  // namespace

TEST(ConfidenceLoss, ZeroForAPerfectPredictionWithUnitConfidence) {
  const Case c = small_case();
  EXPECT_NEAR(loss(c, 0.2, "none"), 0.0, 1e-7);
  EXPECT_NEAR(loss(c, 0.2, "avg_dis"), 0.0, 1e-7);
}

TEST(ConfidenceLoss, ScaleNormalisedIgnoresGlobalScaleMetricDoesNot) {
  Case c = small_case();
  c.p1 = c.g1 * 3;
  c.p2 = c.g2 * 3;
  EXPECT_NEAR(loss(c, 0.2, "avg_dis"), 0.0, 1e-6);
  // Metric: per pixel ||2 X||; view 1 mean (2*sqrt5 + 2*5)/2... pixel norms: |(1,0,2)| = sqrt5, |(0,3,4)| = 5.
  const double v1 = (2 * std::sqrt(5.0) + 2 * 5.0) / 2, v2 = 2 * 5.0;  // view 2: only (0,0,5) is valid
  EXPECT_NEAR(loss(c, 0.2, "none"), v1 + v2, 1e-5);
}

TEST(ConfidenceLoss, HandComputedWithConfidenceAndInvalidPixels) {
  Case c = small_case();
  c.p1 = c.g1 + torch::tensor({0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f}).view({1, 1, 2, 3});  // pixel 0 off by 1
  c.c1 = torch::tensor({2.0f, 3.0f}).view({1, 1, 2});
  c.p2 = torch::tensor({0.0f, 0.0f, 7.0f, 1e6f, -1e6f, 1e6f}).view({1, 1, 2, 3});  // invalid pixel is garbage
  c.c2 = torch::tensor({1.5f, 100.0f}).view({1, 1, 2});
  const double a = 0.3;
  const double view1 = ((2 * 1 - a * std::log(2.0)) + (3 * 0 - a * std::log(3.0))) / 2;
  const double view2 = 1.5 * 2 - a * std::log(1.5);
  EXPECT_NEAR(loss(c, a, "none"), view1 + view2, 1e-5);
  // avg_dis: both clouds divided by their mean norm over the three valid pixels.
  const double gs = (std::sqrt(5.0) + 5 + 5) / 3, ps = (std::sqrt(1 + 9.0) + 5 + 7) / 3;
  auto d = [&](double px, double py, double pz, double gx, double gy, double gz) {
    return std::sqrt(std::pow(px / ps - gx / gs, 2) + std::pow(py / ps - gy / gs, 2) + std::pow(pz / ps - gz / gs, 2));
  };
  const double n1 = ((2 * d(1, 0, 3, 1, 0, 2) - a * std::log(2.0)) + (3 * d(0, 3, 4, 0, 3, 4) - a * std::log(3.0))) / 2;
  const double n2 = 1.5 * d(0, 0, 7, 0, 0, 5) - a * std::log(1.5);
  EXPECT_NEAR(loss(c, a, "avg_dis"), n1 + n2, 1e-5);
}

TEST(ConfidenceLoss, BatchIsTheMeanOfSamplesAndGradientsFlow) {
  Case a = small_case(), b = small_case();
  b.p1 = b.g1 * 1.5;  // metric error in sample b only
  auto cat = [](const Tensor& x, const Tensor& y) { return torch::cat({x, y}, 0); };
  Tensor p1 = cat(a.p1, b.p1).set_requires_grad(true), c1 = cat(a.c1, b.c1).set_requires_grad(true);
  const auto l = train::confidence_loss(p1, c1, cat(a.g1, b.g1), cat(a.v1, b.v1), cat(a.p2, b.p2), cat(a.c2, b.c2),
                                        cat(a.g2, b.g2), cat(a.v2, b.v2), 0.2, "none");
  EXPECT_NEAR(l.loss.item<double>(), (loss(a, 0.2, "none") + loss(b, 0.2, "none")) / 2, 1e-6);
  l.loss.backward();
  EXPECT_TRUE(torch::isfinite(p1.grad()).all().item<bool>());
  EXPECT_GT(p1.grad().abs().sum().item<double>(), 0);
  // d/dC of (C d - alpha log C) at C = 1 is d - alpha, halved by the batch mean and the pixel mean.
  const double d0 = 0.5 * std::sqrt(5.0);
  EXPECT_NEAR(c1.grad()[1][0][0].item<double>(), (d0 - 0.2) / 2 / 2, 1e-5);
}

TEST(ConfidenceLoss, RejectsUnknownNormalisation) {
  const Case c = small_case();
  EXPECT_THROW(loss(c, 0.2, "median"), skyreg::Error);
}

TEST(LearningRate, WarmupThenCosineToTheFloor) {
  train::TrainOptions o;
  o.lr = 1e-3;
  o.min_lr_ratio = 0.1;
  o.warmup = 10;
  o.steps = 110;
  EXPECT_NEAR(train::learning_rate(o, 0), 1e-4, 1e-12);
  EXPECT_NEAR(train::learning_rate(o, 9), 1e-3, 1e-12);
  EXPECT_NEAR(train::learning_rate(o, 10), 1e-3, 1e-12);
  EXPECT_NEAR(train::learning_rate(o, 60), 1e-4 + 0.5 * 9e-4, 1e-12);  // half-way: the mean of peak and floor
  EXPECT_NEAR(train::learning_rate(o, 110), 1e-4, 1e-12);
  for (int s = 11; s < 110; ++s) EXPECT_LT(train::learning_rate(o, s), train::learning_rate(o, s - 1));
}
