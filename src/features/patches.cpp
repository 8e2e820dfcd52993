#include "skyreg/features/patches.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"

namespace skyreg::features {

cv::Mat oriented_patches(const cv::Mat& gray, const std::vector<cv::KeyPoint>& keypoints, int side, double magnification) {
  if (gray.empty() || gray.channels() != 1) fail("patches are cut from a single-channel image");
  if (side < 2 || !(magnification > 0)) fail("a patch needs a side of at least 2 pixels and a positive magnification");
  const int n = int(keypoints.size());
  cv::Mat out(n, side * side, CV_32F);
  if (n == 0) return out;
  // Pyramid level of each keypoint: one patch pixel spans `step` image pixels at level 0, and
  // step / 2^L, in [1, 2), at level L (cv::pyrDown's pixel k sits on the finer level's pixel 2k).
  std::vector<int> level(size_t(n), 0);
  int deepest = 0;
  for (int i = 0; i < n; ++i) {
    const double step = 2 * magnification * keypoints[size_t(i)].size / side;
    if (!(std::isfinite(step) && keypoints[size_t(i)].size > 0)) fail("a keypoint without a positive size has no patch");
    level[size_t(i)] = step >= 2 ? int(std::floor(std::log2(step))) : 0;
    deepest = std::max(deepest, level[size_t(i)]);
  }
  std::vector<cv::Mat> pyramid{cv::Mat()};
  gray.convertTo(pyramid[0], CV_32F);
  while (int(pyramid.size()) <= deepest && std::min(pyramid.back().cols, pyramid.back().rows) >= 2) {
    cv::Mat next;
    cv::pyrDown(pyramid.back(), next);
    pyramid.push_back(next);
  }
  cv::parallel_for_(cv::Range(0, n), [&](const cv::Range& range) {
    for (int i = range.start; i < range.end; ++i) {
      const cv::KeyPoint& k = keypoints[size_t(i)];
      const int l = std::min(level[size_t(i)], int(pyramid.size()) - 1);
      const double shrink = std::ldexp(1.0, -l);
      const double h = magnification * k.size * shrink, a = double(k.angle) * M_PI / 180;
      const double c = std::cos(a), s = std::sin(a);
      // Patch pixel (x, y) -> level-l pixel: centre + h R(a) ((2x + 1) / side - 1, (2y + 1) / side - 1).
      const double u = 2.0 / side, o = 1.0 / side - 1;
      const double cx = k.pt.x * shrink, cy = k.pt.y * shrink;
      const cv::Matx23d m(h * c * u, -h * s * u, cx + h * (c * o - s * o),  //
                          h * s * u, h * c * u, cy + h * (s * o + c * o));
      cv::Mat patch(side, side, CV_32F, out.ptr<float>(i));
      cv::warpAffine(pyramid[size_t(l)], patch, m, patch.size(), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
    }
  });
  return out;
}

}  // namespace skyreg::features
