#include "skyreg/recon/procrustes.hpp"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/SVD>
#include <algorithm>
#include <cmath>
#include <random>

#include "skyreg/core/error.hpp"

namespace skyreg::recon {

Similarity umeyama(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                   const std::vector<double>& w, bool with_scale) {
  const size_t n = src.size();
  if (n != dst.size() || (!w.empty() && w.size() != n)) fail("umeyama: point sets of different sizes");
  double W = 0;
  Eigen::Vector3d ms = Eigen::Vector3d::Zero(), md = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < n; ++i) {
    const double wi = w.empty() ? 1.0 : w[i];
    W += wi;
    ms += wi * src[i];
    md += wi * dst[i];
  }
  if (n < 3 || !(W > 0)) fail("umeyama: needs at least 3 points with positive weight");
  ms /= W;
  md /= W;
  Eigen::Matrix3d S = Eigen::Matrix3d::Zero();
  double var = 0;
  for (size_t i = 0; i < n; ++i) {
    const double wi = w.empty() ? 1.0 : w[i];
    const Eigen::Vector3d a = src[i] - ms, b = dst[i] - md;
    S += wi * b * a.transpose();
    var += wi * a.squaredNorm();
  }
  S /= W;
  var /= W;
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(S, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Vector3d d = Eigen::Vector3d::Ones();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) d.z() = -1;  // a rotation, not a reflection
  Similarity s;
  s.R = svd.matrixU() * d.asDiagonal() * svd.matrixV().transpose();
  s.scale = with_scale ? (var > 0 ? svd.singularValues().dot(d) / var : 1.0) : 1.0;
  s.t = md - s.scale * s.R * ms;
  return s;
}

namespace {
double median_of(std::vector<double> v) {
  const size_t k = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + long(k), v.end());
  return v[k];
}
}  // namespace

RobustSimilarity umeyama_robust(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                                const std::vector<double>& w, bool with_scale, int samples, uint64_t seed) {
  const size_t n = src.size();
  if (n < 3 || n != dst.size()) fail("umeyama_robust: needs two point sets of the same size, at least 3 points");
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<size_t> pick(0, n - 1);
  // Residuals are scored on a fixed subset for speed on large maps.
  std::vector<size_t> probe;
  const size_t stride = std::max<size_t>(1, n / 2000);
  for (size_t i = 0; i < n; i += stride) probe.push_back(i);
  std::vector<double> r2(probe.size());
  double best = INFINITY;
  Similarity best_sim = umeyama(src, dst, w, with_scale);
  for (int k = 0; k < samples; ++k) {
    const size_t a = pick(rng), b = pick(rng), c = pick(rng);
    if (a == b || b == c || a == c) continue;
    const Eigen::Vector3d e1 = src[b] - src[a], e2 = src[c] - src[a];
    if (e1.cross(e2).norm() < 1e-9 * (e1.squaredNorm() + e2.squaredNorm())) continue;  // collinear
    const Similarity s = umeyama({src[a], src[b], src[c]}, {dst[a], dst[b], dst[c]}, {}, with_scale);
    for (size_t j = 0; j < probe.size(); ++j) r2[j] = (s.apply(src[probe[j]]) - dst[probe[j]]).squaredNorm();
    const double med = median_of(r2);
    if (med < best) { best = med; best_sim = s; }
  }
  RobustSimilarity out;
  out.sim = best_sim;
  out.inlier.assign(n, 0);
  std::vector<uint8_t> previous;
  for (int round = 0; round < 5; ++round) {
    std::vector<double> res(n);
    for (size_t i = 0; i < n; ++i) res[i] = (out.sim.apply(src[i]) - dst[i]).norm();
    const double sigma = 1.4826 * median_of(res) + 1e-12;
    std::vector<Eigen::Vector3d> s_in, d_in;
    std::vector<double> w_in;
    double ss = 0;
    previous = out.inlier;
    for (size_t i = 0; i < n; ++i) {
      out.inlier[i] = res[i] <= 2.5 * sigma;
      if (!out.inlier[i]) continue;
      s_in.push_back(src[i]);
      d_in.push_back(dst[i]);
      w_in.push_back(w.empty() ? 1.0 : w[i]);
      ss += res[i] * res[i];
    }
    if (s_in.size() < 3) break;
    out.inlier_rms = std::sqrt(ss / double(s_in.size()));
    // The same inliers as the round before give the same fit again, and every later round repeats
    // it: stop (the result is the one all five rounds give).
    if (round > 0 && out.inlier == previous) break;
    out.sim = umeyama(s_in, d_in, w_in, with_scale);
  }
  return out;
}

}  // namespace skyreg::recon
