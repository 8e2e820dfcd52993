#include "skyreg/match/knn.hpp"

#include <Eigen/Core>
#include <opencv2/core/hal/hal.hpp>
#include <opencv2/features2d.hpp>

#include <algorithm>

#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"

namespace skyreg::match {

std::vector<std::vector<cv::DMatch>> knn_match(const cv::Mat& query, const cv::Mat& train, int k, bool binary) {
  std::vector<std::vector<cv::DMatch>> out;
  if (k < 1) fail("knn_match: k must be at least 1");
  if (query.empty() || train.empty()) {
    out.resize(size_t(query.rows));
    return out;
  }
  if (query.cols != train.cols || query.type() != train.type())
    fail("knn_match: descriptors of different sizes or types (" + std::to_string(query.cols) + " and " +
         std::to_string(train.cols) + " columns)");
  if (binary || query.type() != CV_32F) {
    cv::BFMatcher(binary ? cv::NORM_HAMMING : cv::NORM_L2).knnMatch(query, train, out, k);
    return out;
  }
  const cv::Mat q = query.isContinuous() ? query : query.clone(), t = train.isContinuous() ? train : train.clone();
  const int n = q.rows, m = t.rows, d = q.cols;
  using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMajor> Q(q.ptr<float>(), n, d), T(t.ptr<float>(), m, d);
  const Eigen::VectorXf t_norm = T.rowwise().squaredNorm();
  const int keep = std::min(k, m), candidates = std::min(k + 2, m);
  out.assign(size_t(n), {});
  // Query blocks small enough that a block's m x B scores stay near 32 MB.
  const int block = std::clamp(int((size_t(8) << 20) / size_t(m)), 16, 1024);
  Eigen::MatrixXf scores;  // column-major m x B: one query per column
  for (int a = 0; a < n; a += block) {
    const int b = std::min(block, n - a);
    scores.noalias() = T * Q.middleRows(a, b).transpose();  // on the BLAS (EIGEN_USE_BLAS)
    constexpr int kPerTask = 32;
    parallel_for_each_index(size_t((b + kPerTask - 1) / kPerTask), default_thread_count(), [&](size_t task) {
      std::vector<float> top_rank(static_cast<size_t>(candidates));
      std::vector<int> top_index(static_cast<size_t>(candidates));
      for (int j = int(task) * kPerTask; j < std::min(b, int(task + 1) * kPerTask); ++j) {
        // The `candidates` lowest of ||q - t||^2 - ||q||^2 = ||t||^2 - 2 q.t, kept sorted (ties: lower index).
        const float* s = scores.col(j).data();
        int filled = 0;
        for (int i = 0; i < m; ++i) {
          const float r = t_norm[i] - 2 * s[i];
          if (filled == candidates && !(r < top_rank[size_t(candidates - 1)])) continue;
          int at = filled < candidates ? filled++ : candidates - 1;
          while (at > 0 && r < top_rank[size_t(at - 1)]) {
            top_rank[size_t(at)] = top_rank[size_t(at - 1)];
            top_index[size_t(at)] = top_index[size_t(at - 1)];
            --at;
          }
          top_rank[size_t(at)] = r;
          top_index[size_t(at)] = i;
        }
        const int row = a + j;
        std::vector<cv::DMatch> best;
        for (int c = 0; c < filled; ++c) {
          const int i = top_index[size_t(c)];
          // OpenCV's own kernel, as BFMatcher's NORM_L2 distance: sqrt of normL2Sqr_.
          const float dist = std::sqrt(cv::hal::normL2Sqr_(q.ptr<float>(row), t.ptr<float>(i), d));
          best.emplace_back(row, i, dist);
        }
        std::sort(best.begin(), best.end(), [](const cv::DMatch& x, const cv::DMatch& y) {
          return x.distance < y.distance || (x.distance == y.distance && x.trainIdx < y.trainIdx);
        });
        best.resize(size_t(keep));  // filled >= keep: candidates = min(k + 2, m)
        out[size_t(row)] = std::move(best);
      }
    });
  }
  return out;
}

}  // namespace skyreg::match
