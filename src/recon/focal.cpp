#include "skyreg/recon/focal.hpp"

#include <algorithm>
#include <cmath>

#include "skyreg/core/error.hpp"

namespace skyreg::recon {

namespace {
// (pixel - pp) and (x/z, y/z) per pixel, with the reference's nan_to_num(posinf=0, neginf=0): a
// non-finite ratio becomes 0 (so such pixels still count in the means, as in the reference).
struct Rays {
  std::vector<double> pu, pv, qx, qy;
  std::vector<float> conf;
  std::vector<uint8_t> finite;  // the point itself was finite with z != 0
};

// Pixels 0, stride, 2 stride, ... of the map (row-major).
Rays rays_of(const PointMapView& p, const Eigen::Vector2d& pp, size_t stride = 1) {
  if (p.width <= 0 || p.height <= 0 || !p.xyz) fail("focal estimation needs a non-empty point map");
  const size_t n = (size_t(p.width) * size_t(p.height) + stride - 1) / stride;
  Rays r;
  r.pu.resize(n);
  r.pv.resize(n);
  r.qx.resize(n);
  r.qy.resize(n);
  r.conf.assign(n, 1.0f);
  r.finite.resize(n);
  auto clean = [](double v) { return std::isfinite(v) ? v : 0.0; };
  for (size_t k = 0; k < n; ++k) {
    const size_t i = k * stride;
    const double x = p.xyz[3 * i], y = p.xyz[3 * i + 1], z = p.xyz[3 * i + 2];
    r.pu[k] = double(i % size_t(p.width)) - pp.x();
    r.pv[k] = double(i / size_t(p.width)) - pp.y();
    r.qx[k] = clean(x / z);
    r.qy[k] = clean(y / z);
    r.finite[k] = std::isfinite(x) && std::isfinite(y) && std::isfinite(z) && z != 0;
    if (p.confidence) r.conf[k] = std::isfinite(p.confidence[i]) ? std::max(0.0f, p.confidence[i]) : 0.0f;
  }
  return r;
}

double focal_base(const PointMapView& p) { return std::max(p.height, p.width) / (2 * std::tan(M_PI / 6)); }

double median_of(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  const size_t k = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + long(k), v.end());
  if (v.size() % 2) return v[k];
  const double hi = v[k];
  return (*std::max_element(v.begin(), v.begin() + long(k)) + hi) / 2;
}

// The weighted median of `v` (weights `w` > 0): where the cumulative weight of the sorted values
// reaches half the total, the mean of the two values there when it lands exactly on half. With
// equal weights this is median_of, which is used then (nth_element instead of a sort: this runs
// inside the 5 ms recon budget).
double weighted_median_of(std::vector<double> v, const std::vector<double>& w) {
  if (v.empty()) return std::nan("");
  if (std::all_of(w.begin(), w.end(), [&](double x) { return x == w.front(); })) return median_of(std::move(v));
  std::vector<size_t> order(v.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(), [&](size_t a, size_t b) { return v[a] < v[b]; });
  double total = 0;
  for (const double x : w) total += x;
  double cum = 0;
  for (size_t k = 0; k < order.size(); ++k) {
    cum += w[order[k]];
    if (cum > total / 2) return v[order[k]];
    if (cum == total / 2) return k + 1 < order.size() ? (v[order[k]] + v[order[k + 1]]) / 2 : v[order[k]];
  }
  return v[order.back()];
}
}  // namespace

double focal_weiszfeld(const PointMapView& p, const Eigen::Vector2d& pp, double min_factor, double max_factor) {
  const Rays r = rays_of(p, pp);
  const size_t n = r.pu.size();
  std::vector<double> dot_xy_px(n), dot_xy_xy(n);
  double a = 0, b = 0;
  for (size_t i = 0; i < n; ++i) {
    dot_xy_px[i] = r.qx[i] * r.pu[i] + r.qy[i] * r.pv[i];
    dot_xy_xy[i] = r.qx[i] * r.qx[i] + r.qy[i] * r.qy[i];
    a += dot_xy_px[i];
    b += dot_xy_xy[i];
  }
  double focal = a / b;  // the means' ratio: the L2 closed form
  for (int it = 0; it < 10; ++it) {
    double wa = 0, wb = 0;
    for (size_t i = 0; i < n; ++i) {
      const double du = r.pu[i] - focal * r.qx[i], dv = r.pv[i] - focal * r.qy[i];
      const double w = 1.0 / std::max(std::sqrt(du * du + dv * dv), 1e-8);
      wa += w * dot_xy_px[i];
      wb += w * dot_xy_xy[i];
    }
    focal = wa / wb;
  }
  const double base = focal_base(p);
  return std::clamp(focal, min_factor * base, max_factor * base);
}

double focal_median(const PointMapView& p, const Eigen::Vector2d& pp) {
  const Rays r = rays_of(p, pp);
  std::vector<double> votes;
  votes.reserve(2 * r.pu.size());
  for (size_t i = 0; i < r.pu.size(); ++i) {
    if (!r.finite[i]) continue;
    const double x = p.xyz[3 * i], y = p.xyz[3 * i + 1], z = p.xyz[3 * i + 2];
    const double fu = r.pu[i] * z / x, fv = r.pv[i] * z / y;  // torch.nanmedian skips NaN (0/0) votes
    if (!std::isnan(fu)) votes.push_back(fu);
    if (!std::isnan(fv)) votes.push_back(fv);
  }
  if (votes.empty()) fail("focal estimation: no finite point in the point map");
  return median_of(votes);
}

FocalEstimate focal_robust(const PointMapView& p, const Eigen::Vector2d& pp, int iterations) {
  // Beyond ~20k pixels more rays add no accuracy to one scalar: a regular subset (only its rays are
  // computed).
  const size_t stride = std::max<size_t>(1, size_t(std::max(p.width, 0)) * size_t(std::max(p.height, 0)) / 20000);
  const Rays r = rays_of(p, pp, stride);
  const size_t n = r.pu.size();
  FocalEstimate e;
  // Votes only where the ray is well away from the principal axis (there a vote divides by ~0).
  // The start and the residual scale are confidence-weighted medians, so that confident pixels
  // decide them even where unconfident ones are the majority.
  std::vector<double> votes, vote_w;
  for (size_t i = 0; i < n; ++i) {
    if (!r.finite[i] || r.conf[i] <= 0) continue;
    ++e.used;
    if (std::abs(r.pu[i]) > 2 && std::abs(r.qx[i]) > 1e-9 && r.pu[i] / r.qx[i] > 0) {
      votes.push_back(r.pu[i] / r.qx[i]);
      vote_w.push_back(r.conf[i]);
    }
    if (std::abs(r.pv[i]) > 2 && std::abs(r.qy[i]) > 1e-9 && r.pv[i] / r.qy[i] > 0) {
      votes.push_back(r.pv[i] / r.qy[i]);
      vote_w.push_back(r.conf[i]);
    }
  }
  if (votes.empty()) fail("focal estimation: no usable point (all non-finite, on the optical axis or behind)");
  double focal = weighted_median_of(votes, vote_w);
  std::vector<double> res(n);
  for (int it = 0; it < iterations; ++it) {
    std::vector<double> inl, inl_w;
    for (size_t i = 0; i < n; ++i) {
      if (!r.finite[i] || r.conf[i] <= 0) { res[i] = INFINITY; continue; }
      res[i] = std::hypot(r.pu[i] - focal * r.qx[i], r.pv[i] - focal * r.qy[i]);
      inl.push_back(res[i]);
      inl_w.push_back(r.conf[i]);
    }
    const double scale = 1.4826 * weighted_median_of(inl, inl_w);
    const double cut = 3 * scale + 0.5;  // half a pixel of slack for noise-free maps
    double wa = 0, wb = 0;
    size_t kept = 0;
    std::vector<double> kept_res;
    for (size_t i = 0; i < n; ++i) {
      if (!(res[i] <= cut)) continue;
      const double w = r.conf[i];
      wa += w * (r.qx[i] * r.pu[i] + r.qy[i] * r.pv[i]);
      wb += w * (r.qx[i] * r.qx[i] + r.qy[i] * r.qy[i]);
      ++kept;
      kept_res.push_back(res[i]);
    }
    if (kept < 3 || !(wb > 0)) break;
    const double next = wa / wb;
    e.inliers = kept;
    e.residual_px = median_of(kept_res);
    const bool converged = std::abs(next - focal) < 1e-9 * std::abs(focal);
    focal = next;
    if (converged) break;
  }
  e.focal = focal;
  return e;
}

}  // namespace skyreg::recon
