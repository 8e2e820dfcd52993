#pragma once
// Similarity transforms between point sets (Umeyama 1991), weighted and robust: the paper's relative
// pose from point maps (Sec. 3.3), and the geo-anchoring of a predicted frame to ECEF.
#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace skyreg::recon {

struct Similarity {
  double scale = 1;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();
  Eigen::Vector3d apply(const Eigen::Vector3d& x) const { return scale * (R * x) + t; }
};

// argmin over s, R, t of sum_i w_i |s R src_i + t - dst_i|^2 (w empty: all 1). Eigen::umeyama has no
// weights, hence this short version of the same closed form. Throws with fewer than 3 points.
Similarity umeyama(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                   const std::vector<double>& w = {}, bool with_scale = true);

struct RobustSimilarity {
  Similarity sim;
  std::vector<uint8_t> inlier;
  double inlier_rms = 0;  // residual RMS of the inliers, in dst units
};
// Least-median-of-squares over seeded 3-point samples (no threshold to tune: up to half the points may
// be outliers), then weighted Umeyama on the points within 2.5 robust sigmas, refined a few rounds.
// Deterministic for a given seed.
RobustSimilarity umeyama_robust(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                                const std::vector<double>& w = {}, bool with_scale = true, int samples = 300,
                                uint64_t seed = 1);

}  // namespace skyreg::recon
