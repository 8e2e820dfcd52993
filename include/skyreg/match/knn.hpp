#pragma once
// k nearest neighbours of keypoint descriptors, what cv::BFMatcher::knnMatch(query, train, out, k)
// returns, for the L2 (float) descriptors much faster: candidates ranked by blocked matrix products
// on the BLAS (||q - t||^2 = ||q||^2 + ||t||^2 - 2 q.t), then the best k + 2 of each query re-scored
// with OpenCV's own distance kernel, so distances are bit for bit BFMatcher's and the neighbours the
// same but for candidates the products rank within rounding of each other. 8000 x 8000 SIFT
// descriptors: see bench_recon BM_KnnMatch (BFMatcher in the same run). Binary descriptors (ORB,
// AKAZE: Hamming distance) go to BFMatcher as they are.
#include <vector>

#include <opencv2/core.hpp>

namespace skyreg::match {

// Per query row, up to k matches (queryIdx, trainIdx, distance), nearest first (ties: lower train
// index first); fewer when train has fewer rows. Throws skyreg::Error when the descriptor sizes
// or types differ.
std::vector<std::vector<cv::DMatch>> knn_match(const cv::Mat& query, const cv::Mat& train, int k, bool binary);

// knn_match(query, train, k_query, binary) and knn_match(train, query, k_train, binary) at once: the
// float descriptors' products are made once for both (pnp-dem needs the query's 2 nearest reference
// keypoints and every reference keypoint's 5 nearest query ones).
struct KnnBothWays {
  std::vector<std::vector<cv::DMatch>> query_to_train, train_to_query;
};
KnnBothWays knn_match_both_ways(const cv::Mat& query, const cv::Mat& train, int k_query, int k_train, bool binary);

}  // namespace skyreg::match
