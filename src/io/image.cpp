#include "skyreg/io/image.hpp"

#include <opencv2/imgcodecs.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

cv::Mat read_image_bgr(const std::string& path) {
  if (!path_exists(path)) fail(path, "no such file");
  cv::Mat img = cv::imread(path, cv::IMREAD_COLOR);
  if (img.empty()) fail(path, "not a readable image (corrupt or unsupported format)");
  return img;
}

void write_image(const std::string& path, const cv::Mat& image) {
  if (image.empty()) fail(path, "refusing to write an empty image");
  write_atomically(path, [&](const std::string& tmp) {
    bool ok = false;
    try {
      ok = cv::imwrite(tmp, image);
    } catch (const cv::Exception& e) {
      fail(path, std::string("cannot encode image: ") + e.what());
    }
    if (!ok) fail(path, "cannot encode image (unsupported extension or folder not writable)");
  });
}

}  // namespace skyreg::io
