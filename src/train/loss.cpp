// The confidence-weighted regression loss (DUSt3R, Sec. 3.4 of the paper) and the LR schedule.
#include <cmath>

#include "skyreg/core/error.hpp"
#include "skyreg/train/trainer.hpp"

namespace skyreg::train {

using torch::Tensor;

namespace {

// Mean distance to the origin over the valid pixels of both views, per sample: (B,1,1,1).
Tensor average_distance(const Tensor& p1, const Tensor& v1, const Tensor& p2, const Tensor& v2) {
  const Tensor d = (p1.norm(2, -1) * v1).sum({1, 2}) + (p2.norm(2, -1) * v2).sum({1, 2});
  const Tensor n = v1.sum({1, 2}) + v2.sum({1, 2});
  return (d / n.clamp_min(1)).clamp_min(1e-8).view({-1, 1, 1, 1});
}

}  // namespace

LossParts confidence_loss(const Tensor& pred1, const Tensor& conf1, const Tensor& gt1, const Tensor& valid1,
                          const Tensor& pred2, const Tensor& conf2, const Tensor& gt2, const Tensor& valid2,
                          double alpha, const std::string& norm) {
  if (norm != "avg_dis" && norm != "none") fail("unknown loss normalisation '" + norm + "' (avg_dis, none)");
  const Tensor v1 = valid1.to(pred1.scalar_type()), v2 = valid2.to(pred2.scalar_type());
  // Ground truth is zero where invalid; masked so a stray value there never reaches the loss.
  Tensor g1 = gt1 * v1.unsqueeze(-1), g2 = gt2 * v2.unsqueeze(-1);
  Tensor p1 = pred1, p2 = pred2;
  if (norm == "avg_dis") {
    const Tensor gs = average_distance(g1, v1, g2, v2);
    const Tensor ps = average_distance(p1, v1, p2, v2);
    g1 = g1 / gs, g2 = g2 / gs, p1 = p1 / ps, p2 = p2 / ps;
  }
  auto view_term = [&](const Tensor& p, const Tensor& g, const Tensor& c, const Tensor& v, Tensor& dist_sum) {
    const Tensor dist = (p - g).norm(2, -1);
    dist_sum = (dist * v).sum();
    const Tensor per_pixel = c * dist - alpha * torch::log(c);
    return (per_pixel * v).sum({1, 2}) / v.sum({1, 2}).clamp_min(1);  // (B,)
  };
  Tensor d1, d2;
  const Tensor per_sample = view_term(p1, g1, conf1, v1, d1) + view_term(p2, g2, conf2, v2, d2);
  LossParts out;
  out.loss = per_sample.mean();
  const double n = (v1.sum() + v2.sum()).item<double>();
  out.regression = n > 0 ? (d1 + d2).item<double>() / n : 0.0;
  return out;
}

double learning_rate(const TrainOptions& o, int64_t step) {
  if (o.warmup > 0 && step < o.warmup) return o.lr * double(step + 1) / double(o.warmup);
  const double span = double(std::max<int64_t>(1, o.steps - o.warmup));
  const double t = std::min(1.0, double(step - o.warmup) / span);
  const double lo = o.lr * o.min_lr_ratio;
  return lo + (o.lr - lo) * 0.5 * (1 + std::cos(M_PI * t));
}

}  // namespace skyreg::train
