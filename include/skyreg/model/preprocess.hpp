#pragma once
// Images in and point maps out as the reference does it (dust3r.utils.image.load_images): the long
// side resized to `long_side`, a centred crop to multiples of 16, RGB normalised to [-1, 1]; and the
// network's outputs resampled back onto the original pixels.
#include <torch/torch.h>

#include <opencv2/core.hpp>

namespace skyreg::model {

struct NetworkImage {
  torch::Tensor tensor;       // (1,3,h,w) float32 RGB in [-1,1]
  int width = 0, height = 0;  // of the original image
  double scale_x = 1, scale_y = 1;  // resized size / original size
  int crop_x = 0, crop_y = 0;       // top-left of the crop in the resized image
};
NetworkImage prepare_image(const cv::Mat& bgr, int long_side = 512);

// A (h,w,C) float map of the network's crop sampled (bilinear, NaN outside the crop) at every
// original pixel centre: returns (H,W,C) float32 row-major, C channels interleaved.
std::vector<float> to_original_pixels(const torch::Tensor& map_hwc, const NetworkImage& im);

}  // namespace skyreg::model
