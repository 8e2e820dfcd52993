#pragma once
// Square grey patches around keypoints, as patch descriptors (HardTFeat) take them: centred on the
// keypoint, turned to its orientation, and covering a region in proportion to its size.
#include <vector>

#include <opencv2/core.hpp>

namespace skyreg::features {

// One row of side*side float values per keypoint, from the 8-bit or float single-channel `gray`.
// Patch pixel (i, j) (row, column) samples the image at
//   pt + half_width * R(angle) * ((2j + 1) / side - 1, (2i + 1) / side - 1),
// half_width = magnification * size, R(a) the turn by a degrees in image axes (x right, y down:
// clockwise on screen), so a keypoint's own direction (OpenCV's angle: SIFT's is clockwise on screen)
// becomes the patch's +x, and the patch of a turned image is the same. Bilinear, at the Gaussian pyramid level
// (cv::pyrDown) where one patch pixel spans 1 to 2 of its pixels, so that a large keypoint's patch
// is not aliased; outside the image the border is replicated.
cv::Mat oriented_patches(const cv::Mat& gray, const std::vector<cv::KeyPoint>& keypoints, int side, double magnification);

}  // namespace skyreg::features
