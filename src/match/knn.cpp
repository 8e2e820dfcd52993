#include "skyreg/match/knn.hpp"

#include <Eigen/Core>
#include <opencv2/core/hal/hal.hpp>
#include <opencv2/features2d.hpp>

#include <algorithm>
#include <exception>

#include "skyreg/core/error.hpp"

namespace skyreg::match {

namespace {

// fn(i) for i in [0, n) on OpenMP's threads, those the BLAS's products just ran on (see
// CMakeLists.txt); the first exception is re-thrown here.
template <class Fn>
void omp_for_each_index(int n, Fn&& fn) {
  std::exception_ptr error;
#pragma omp parallel for schedule(dynamic)
  for (int i = 0; i < n; ++i) {
    try {
      fn(i);
    } catch (...) {
#pragma omp critical(skyreg_knn_error)
      if (!error) error = std::current_exception();
    }
  }
  if (error) std::rethrow_exception(error);
}

// The `candidates` lowest ranks seen so far, sorted (ties: the index offered first, i.e. the lower).
struct TopCandidates {
  float* rank;
  int* index;
  int size, filled = 0;
  void offer(float r, int i) {
    if (filled == size && !(r < rank[size - 1])) return;
    int at = filled < size ? filled++ : size - 1;
    while (at > 0 && r < rank[at - 1]) {
      rank[at] = rank[at - 1];
      index[at] = index[at - 1];
      --at;
    }
    rank[at] = r;
    index[at] = i;
  }
};

// The candidates of row `row` of `a` among the rows of `b`, re-scored with OpenCV's own kernel, as
// BFMatcher's NORM_L2 distance (sqrt of normL2Sqr_), the nearest `keep` (ties: lower index).
std::vector<cv::DMatch> rescored(const cv::Mat& a, int row, const cv::Mat& b, const int* index, int filled, int keep) {
  std::vector<cv::DMatch> best;
  for (int c = 0; c < filled; ++c)
    best.emplace_back(row, index[c], std::sqrt(cv::hal::normL2Sqr_(a.ptr<float>(row), b.ptr<float>(index[c]), a.cols)));
  std::sort(best.begin(), best.end(), [](const cv::DMatch& x, const cv::DMatch& y) {
    return x.distance < y.distance || (x.distance == y.distance && x.trainIdx < y.trainIdx);
  });
  best.resize(size_t(std::min(keep, filled)));
  return best;
}

void check(const cv::Mat& query, const cv::Mat& train, int k) {
  if (k < 1) fail("knn_match: k must be at least 1");
  if (!query.empty() && !train.empty() && (query.cols != train.cols || query.type() != train.type()))
    fail("knn_match: descriptors of different sizes or types (" + std::to_string(query.cols) + " and " +
         std::to_string(train.cols) + " columns)");
}

// Both directions from one pass of blocked products (k_train 0: the query side only). Candidates
// rank by ||q - t||^2 less the norm of the side being matched: ||t||^2 - 2 q.t for a query row,
// ||q||^2 - 2 q.t for a train row.
KnnBothWays knn_float(const cv::Mat& query, const cv::Mat& train, int k_query, int k_train) {
  const cv::Mat q = query.isContinuous() ? query : query.clone(), t = train.isContinuous() ? train : train.clone();
  const int n = q.rows, m = t.rows, d = q.cols;
  using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  const Eigen::Map<const RowMajor> Q(q.ptr<float>(), n, d), T(t.ptr<float>(), m, d);
  const Eigen::VectorXf t_norm = T.rowwise().squaredNorm();
  KnnBothWays out;
  out.query_to_train.assign(size_t(n), {});
  const int candidates = std::min(k_query + 2, m);
  // Per train row, its candidates among all query rows so far (k_train > 0).
  const int train_candidates = k_train > 0 ? std::min(k_train + 2, n) : 0;
  Eigen::VectorXf q_norm;
  std::vector<float> train_rank(size_t(m) * size_t(train_candidates));
  std::vector<int> train_index(train_rank.size()), train_filled(k_train > 0 ? size_t(m) : 0, 0);
  if (k_train > 0) q_norm = Q.rowwise().squaredNorm();
  // Query blocks small enough that a block's m x B scores stay near 32 MB.
  const int block = std::clamp(int((size_t(8) << 20) / size_t(m)), 16, 1024);
  Eigen::MatrixXf scores;  // column-major m x B: one query per column
  for (int a = 0; a < n; a += block) {
    const int b = std::min(block, n - a);
    scores.noalias() = T * Q.middleRows(a, b).transpose();  // on the BLAS (EIGEN_USE_BLAS)
    constexpr int kPerTask = 32;
    omp_for_each_index((b + kPerTask - 1) / kPerTask, [&](int task) {
      std::vector<float> top_rank(static_cast<size_t>(candidates));
      std::vector<int> top_index(static_cast<size_t>(candidates));
      for (int j = task * kPerTask; j < std::min(b, (task + 1) * kPerTask); ++j) {
        TopCandidates top{top_rank.data(), top_index.data(), candidates};
        const float* s = scores.col(j).data();
        for (int i = 0; i < m; ++i) top.offer(t_norm[i] - 2 * s[i], i);
        out.query_to_train[size_t(a + j)] = rescored(q, a + j, t, top_index.data(), top.filled, k_query);
      }
    });
    if (k_train > 0) {
      constexpr int kRowsPerTask = 64;  // contiguous in each score column
      omp_for_each_index((m + kRowsPerTask - 1) / kRowsPerTask, [&](int task) {
        const int i0 = task * kRowsPerTask, i1 = std::min(m, i0 + kRowsPerTask);
        std::vector<TopCandidates> tops;
        for (int i = i0; i < i1; ++i)
          tops.push_back({train_rank.data() + size_t(i) * size_t(train_candidates),
                          train_index.data() + size_t(i) * size_t(train_candidates), train_candidates, train_filled[size_t(i)]});
        for (int j = 0; j < b; ++j) {
          const float* s = scores.col(j).data();
          const float qn = q_norm[a + j];
          for (int i = i0; i < i1; ++i) tops[size_t(i - i0)].offer(qn - 2 * s[i], a + j);
        }
        for (int i = i0; i < i1; ++i) train_filled[size_t(i)] = tops[size_t(i - i0)].filled;
      });
    }
  }
  if (k_train > 0) {
    out.train_to_query.assign(size_t(m), {});
    omp_for_each_index(m, [&](int row) {
      const size_t i = size_t(row);
      out.train_to_query[i] = rescored(t, row, q, train_index.data() + i * size_t(train_candidates),
                                       train_filled[i], k_train);
    });
  }
  return out;
}

}  // namespace

std::vector<std::vector<cv::DMatch>> knn_match(const cv::Mat& query, const cv::Mat& train, int k, bool binary) {
  check(query, train, k);
  std::vector<std::vector<cv::DMatch>> out;
  if (query.empty() || train.empty()) {
    out.resize(size_t(query.rows));
    return out;
  }
  if (binary || query.type() != CV_32F) {
    cv::BFMatcher(binary ? cv::NORM_HAMMING : cv::NORM_L2).knnMatch(query, train, out, k);
    return out;
  }
  return knn_float(query, train, k, 0).query_to_train;
}

KnnBothWays knn_match_both_ways(const cv::Mat& query, const cv::Mat& train, int k_query, int k_train, bool binary) {
  check(query, train, k_query);
  check(train, query, k_train);
  if (query.empty() || train.empty() || binary || query.type() != CV_32F)
    return {knn_match(query, train, k_query, binary), knn_match(train, query, k_train, binary)};
  return knn_float(query, train, k_query, k_train);
}

}  // namespace skyreg::match
