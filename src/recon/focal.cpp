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

Rays rays_of(const PointMapView& p, const Eigen::Vector2d& pp) {
  if (p.width <= 0 || p.height <= 0 || !p.xyz) fail("focal estimation needs a non-empty point map");
  const size_t n = size_t(p.width) * size_t(p.height);
  Rays r;
  r.pu.resize(n);
  r.pv.resize(n);
  r.qx.resize(n);
  r.qy.resize(n);
  r.conf.assign(n, 1.0f);
  r.finite.resize(n);
  auto clean = [](double v) { return std::isfinite(v) ? v : 0.0; };
  for (size_t i = 0; i < n; ++i) {
    const double x = p.xyz[3 * i], y = p.xyz[3 * i + 1], z = p.xyz[3 * i + 2];
    r.pu[i] = double(i % size_t(p.width)) - pp.x();
    r.pv[i] = double(i / size_t(p.width)) - pp.y();
    r.qx[i] = clean(x / z);
    r.qy[i] = clean(y / z);
    r.finite[i] = std::isfinite(x) && std::isfinite(y) && std::isfinite(z) && z != 0;
    if (p.confidence) r.conf[i] = std::isfinite(p.confidence[i]) ? std::max(0.0f, p.confidence[i]) : 0.0f;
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
  Rays r = rays_of(p, pp);
  // Beyond ~20k pixels more rays add no accuracy to one scalar: keep a regular subset.
  const size_t stride = std::max<size_t>(1, r.pu.size() / 20000);
  if (stride > 1) {
    size_t k = 0;
    for (size_t i = 0; i < r.pu.size(); i += stride, ++k) {
      r.pu[k] = r.pu[i]; r.pv[k] = r.pv[i]; r.qx[k] = r.qx[i]; r.qy[k] = r.qy[i];
      r.conf[k] = r.conf[i]; r.finite[k] = r.finite[i];
    }
    for (auto* v : {&r.pu, &r.pv, &r.qx, &r.qy}) v->resize(k);
    r.conf.resize(k);
    r.finite.resize(k);
  }
  const size_t n = r.pu.size();
  FocalEstimate e;
  // Votes only where the ray is well away from the principal axis (there a vote divides by ~0).
  std::vector<double> votes;
  for (size_t i = 0; i < n; ++i) {
    if (!r.finite[i] || r.conf[i] <= 0) continue;
    ++e.used;
    if (std::abs(r.pu[i]) > 2 && std::abs(r.qx[i]) > 1e-9 && r.pu[i] / r.qx[i] > 0) votes.push_back(r.pu[i] / r.qx[i]);
    if (std::abs(r.pv[i]) > 2 && std::abs(r.qy[i]) > 1e-9 && r.pv[i] / r.qy[i] > 0) votes.push_back(r.pv[i] / r.qy[i]);
  }
  if (votes.empty()) fail("focal estimation: no usable point (all non-finite, on the optical axis or behind)");
  double focal = median_of(votes);
  std::vector<double> res(n);
  for (int it = 0; it < iterations; ++it) {
    std::vector<double> inl;
    for (size_t i = 0; i < n; ++i) {
      if (!r.finite[i] || r.conf[i] <= 0) { res[i] = INFINITY; continue; }
      res[i] = std::hypot(r.pu[i] - focal * r.qx[i], r.pv[i] - focal * r.qy[i]);
      inl.push_back(res[i]);
    }
    const double scale = 1.4826 * median_of(inl);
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
