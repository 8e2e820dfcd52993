#include "skyreg/model/preprocess.hpp"

#include <cmath>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"

namespace skyreg::model {

NetworkImage prepare_image(const cv::Mat& bgr, int long_side) {
  if (bgr.empty() || bgr.type() != CV_8UC3) fail("model input: an 8-bit colour image is needed");
  if (long_side < 16 || long_side % 16) fail("model input: the long side must be a positive multiple of 16");
  NetworkImage im;
  im.width = bgr.cols;
  im.height = bgr.rows;
  const double S = std::max(bgr.cols, bgr.rows);
  const int w = int(std::lround(bgr.cols * long_side / S)), h = int(std::lround(bgr.rows * long_side / S));
  if (w < 16 || h < 16) fail("model input: the image is too elongated for a " + std::to_string(long_side) + " px long side");
  cv::Mat resized;
  // The reference resamples with PIL's Lanczos when shrinking and bicubic when enlarging; OpenCV's
  // area filter is its anti-aliased counterpart for shrinking.
  cv::resize(bgr, resized, cv::Size(w, h), 0, 0, S > long_side ? cv::INTER_AREA : cv::INTER_CUBIC);
  const int cx = w / 2, cy = h / 2, halfw = ((2 * cx) / 16) * 8, halfh = ((2 * cy) / 16) * 8;
  im.crop_x = cx - halfw;
  im.crop_y = cy - halfh;
  im.scale_x = double(w) / bgr.cols;
  im.scale_y = double(h) / bgr.rows;
  cv::Mat crop = resized(cv::Rect(im.crop_x, im.crop_y, 2 * halfw, 2 * halfh)).clone(), rgb;
  cv::cvtColor(crop, rgb, cv::COLOR_BGR2RGB);
  rgb.convertTo(rgb, CV_32FC3, 2.0 / 255.0, -1.0);
  im.tensor = torch::from_blob(rgb.data, {1, rgb.rows, rgb.cols, 3}, torch::kFloat32).permute({0, 3, 1, 2}).contiguous();
  return im;
}

std::vector<float> to_original_pixels(const torch::Tensor& map_hwc, const NetworkImage& im) {
  const torch::Tensor m = map_hwc.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  const int h = int(m.size(0)), w = int(m.size(1)), C = int(m.size(2));
  const float* src = m.data_ptr<float>();
  std::vector<float> out(size_t(im.width) * im.height * C, NAN);
  for (int v = 0; v < im.height; ++v) {
    const double y = (v + 0.5) * im.scale_y - 0.5 - im.crop_y;
    if (y < 0 || y > h - 1) continue;
    const int y0 = std::min(int(y), h - 2 < 0 ? 0 : h - 2);
    const double fy = h > 1 ? y - y0 : 0;
    for (int u = 0; u < im.width; ++u) {
      const double x = (u + 0.5) * im.scale_x - 0.5 - im.crop_x;
      if (x < 0 || x > w - 1) continue;
      const int x0 = std::min(int(x), w - 2 < 0 ? 0 : w - 2);
      const double fx = w > 1 ? x - x0 : 0;
      const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
      float* dst = &out[(size_t(v) * im.width + u) * C];
      for (int c = 0; c < C; ++c) {
        auto at = [&](int yy, int xx) { return double(src[(size_t(yy) * w + xx) * C + c]); };
        dst[c] = float((1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x1)) + fy * ((1 - fx) * at(y1, x0) + fx * at(y1, x1)));
      }
    }
  }
  return out;
}

}  // namespace skyreg::model
