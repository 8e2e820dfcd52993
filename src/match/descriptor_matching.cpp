#include "skyreg/match/descriptor_matching.hpp"

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include <algorithm>
#include <set>

#include "skyreg/core/error.hpp"

namespace skyreg::match {

namespace {

using recon::DescriptorMap;

// Nearest neighbours (largest dot product: the descriptors are unit length) of many descriptors in
// one map, coarse to fine.
class NearestPixel {
 public:
  NearestPixel(const DescriptorMap& to, const ReciprocalOptions& o) : to_(to), o_(o) {
    const int b = std::max(0, std::min(o.border, std::min(to.width, to.height) / 2 - 1));
    x0_ = b, y0_ = b, x1_ = to.width - 1 - b, y1_ = to.height - 1 - b;
    for (int j = y0_; j <= y1_; j += o.coarse)
      for (int i = x0_; i <= x1_; i += o.coarse) coarse_.push_back(j * to.width + i);
    coarse_mat_.resize(to.dim, Eigen::Index(coarse_.size()));
    for (size_t k = 0; k < coarse_.size(); ++k)
      coarse_mat_.col(Eigen::Index(k)) = Eigen::Map<const Eigen::VectorXf>(to.values.data() + size_t(coarse_[k]) * to.dim, to.dim);
  }

  // For each descriptor (columns of `from`), the index (j * width + i) of its nearest pixel and the dot product.
  void find(const Eigen::MatrixXf& from, std::vector<int>& index, std::vector<float>& score) const {
    const Eigen::Index n = from.cols();
    index.assign(size_t(n), -1);
    score.assign(size_t(n), -2.f);
    // In chunks, so the (coarse x chunk) score block stays small; the products run on the BLAS
    // (EIGEN_USE_BLAS: OpenBLAS with its threads, 5x Eigen's own SSE2 kernels in this build).
    constexpr Eigen::Index kChunk = 512;
    Eigen::MatrixXf s;
    for (Eigen::Index a = 0; a < n; a += kChunk) {
      const Eigen::Index m = std::min(kChunk, n - a);
      s.noalias() = coarse_mat_.transpose() * from.middleCols(a, m);  // (coarse, m)
      cv::parallel_for_(cv::Range(0, int(m)), [&](const cv::Range& r) {
        for (int q = r.start; q < r.end; ++q) {
          Eigen::Index best = 0;
          s.col(q).maxCoeff(&best);
          const int ci = coarse_[size_t(best)] % to_.width, cj = coarse_[size_t(best)] / to_.width;
          const float* d = from.col(a + q).data();
          int bi = -1;
          float bs = -2.f;
          for (int j = std::max(y0_, cj - o_.coarse + 1); j <= std::min(y1_, cj + o_.coarse - 1); ++j)
            for (int i = std::max(x0_, ci - o_.coarse + 1); i <= std::min(x1_, ci + o_.coarse - 1); ++i) {
              const float* e = to_.at(i, j);
              float dot = 0;
              for (int k = 0; k < to_.dim; ++k) dot += d[k] * e[k];
              if (dot > bs) bs = dot, bi = j * to_.width + i;
            }
          index[size_t(a + q)] = bi;
          score[size_t(a + q)] = bs;
        }
      });
    }
  }

  bool empty() const { return coarse_.empty(); }

 private:
  const DescriptorMap& to_;
  ReciprocalOptions o_;
  int x0_ = 0, y0_ = 0, x1_ = 0, y1_ = 0;
  std::vector<int> coarse_;
  Eigen::MatrixXf coarse_mat_;
};

Eigen::MatrixXf columns(const DescriptorMap& m, const std::vector<int>& pixels) {
  Eigen::MatrixXf out(m.dim, Eigen::Index(pixels.size()));
  for (size_t k = 0; k < pixels.size(); ++k)
    out.col(Eigen::Index(k)) = Eigen::Map<const Eigen::VectorXf>(m.values.data() + size_t(pixels[k]) * m.dim, m.dim);
  return out;
}

cv::Point2f image_pixel(const DescriptorMap& m, int index) {
  return {float(m.offset_x + (index % m.width) * m.step_x), float(m.offset_y + (index / m.width) * m.step_y)};
}

}  // namespace

Matches reciprocal_matches(const DescriptorMap& query, const DescriptorMap& ref, const ReciprocalOptions& o) {
  if (query.empty() || ref.empty()) fail("descriptor matching: a descriptor map is empty");
  if (query.dim != ref.dim) fail("descriptor matching: descriptors of " + std::to_string(query.dim) + " and " +
                                 std::to_string(ref.dim) + " values");
  if (o.subsample < 1 || o.coarse < 1 || o.max_iterations < 1) fail("descriptor matching: options out of range");
  const size_t nq = size_t(query.width) * query.height, nr = size_t(ref.width) * ref.height;
  if (query.values.size() != nq * size_t(query.dim) || ref.values.size() != nr * size_t(ref.dim))
    fail("descriptor matching: a descriptor map's size disagrees with its values");
  const NearestPixel in_ref(ref, o), in_query(query, o);
  Matches out;
  out.query_keypoints = int(nq);
  out.ref_keypoints = int(nr);
  if (in_ref.empty() || in_query.empty()) return out;

  std::vector<int> xy1;
  const int b = std::min(o.border, std::max(0, std::min(query.width, query.height) / 2 - 1));
  for (int j = b; j < query.height - b; j += o.subsample)
    for (int i = b; i < query.width - b; i += o.subsample) xy1.push_back(j * query.width + i);
  std::set<int> matched;  // query pixels already in a pair
  std::vector<int> to_ref, back;
  std::vector<float> s_ref, s_back;
  for (int it = 0; it < o.max_iterations && !xy1.empty(); ++it) {
    in_ref.find(columns(query, xy1), to_ref, s_ref);
    in_query.find(columns(ref, to_ref), back, s_back);
    std::set<int> next;
    for (size_t k = 0; k < xy1.size(); ++k) {
      if (back[k] == xy1[k]) {  // a fixed point: mutual nearest neighbours
        if (matched.insert(xy1[k]).second) {
          out.query.push_back(image_pixel(query, xy1[k]));
          out.ref.push_back(image_pixel(ref, to_ref[k]));
          out.query_index.push_back(xy1[k]);
          out.ref_index.push_back(to_ref[k]);
          out.ratio.push_back(1.f - s_ref[k]);
        }
      } else if (!matched.count(back[k])) {
        next.insert(back[k]);  // go on from where the cycle came back to
      }
    }
    xy1.assign(next.begin(), next.end());
  }
  return out;
}

}  // namespace skyreg::match
