#include "skyreg/io/image.hpp"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <opencv2/core.hpp>

#include "gdal_api.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/io/geotiff.hpp"

namespace skyreg::io {

namespace detail {
void write_with_driver(const std::string& path, const std::string& tmp, const GeoRaster& r, const char* driver,
                       char** options);
}

namespace {
// An OpenCV image's channels as raster bands in file order (BGR -> RGB).
GeoRaster image_raster(const std::string& path, const cv::Mat& image) {
  std::vector<cv::Mat> ch;
  cv::split(image, ch);
  GeoRaster r;
  r.width = image.cols;
  r.height = image.rows;
  if (ch.size() == 1) r.bands = ch;
  else if (ch.size() == 3) r.bands = {ch[2], ch[1], ch[0]};
  else if (ch.size() == 4) r.bands = {ch[2], ch[1], ch[0], ch[3]};
  else fail(path, "images must have 1, 3 or 4 channels");
  return r;
}
}  // namespace

// Images go through GDAL too (its PNG/JPEG/TIFF drivers), so OpenCV's imgcodecs, which would pull
// GDAL in at start-up anyway, is not linked at all.
cv::Mat read_image_bgr(const std::string& path, cv::Mat* opaque) {
  if (!detail::is_in_memory(path) && !path_exists(path)) fail(path, "no such file");
  if (path_is_directory(path)) fail(path, "is a folder, not an image");
  if (!detail::is_in_memory(path)) {  // said as such, not as GDAL's "unknown error"
    std::error_code ec;
    if (std::filesystem::file_size(path, ec) == 0 && !ec) fail(path, "is empty (0 bytes): a copy cut short?");
    if (::access(path.c_str(), R_OK) != 0) fail(path, std::string("cannot be read: ") + std::strerror(errno));
  }
  detail::gdal();  // a missing GDAL is reported as such, not as a corrupt image
  GeoRaster r;
  try {
    r = read_georaster(path);
  } catch (const Error& e) {
    std::string why = e.what();  // "<path>: <GDAL's or skyreg's reason>"
    if (why.rfind(path + ": ", 0) == 0) why = why.substr(path.size() + 2);
    fail(path, "not a readable image (corrupt, truncated or of an unsupported format): " + why);
  }
  // 16-bit files often hold a 10-, 12- or 14-bit sensor's values: each is scaled by the range its
  // largest value implies (2^bits - 1), so a 12-bit photo is not shown 16x too dark; a full-range
  // 16-bit image becomes exactly its 8-bit version (v / 257). Float images in [0, 1] are scaled by 255.
  double max_value = 0;
  for (size_t i = 0; i < r.bands.size(); ++i) {
    const cv::Mat& b = r.bands[i];
    if (b.depth() == CV_8U) continue;
    if (b.depth() != CV_16U && b.depth() != CV_32F && b.depth() != CV_64F)
      fail(path, std::string("not an 8- or 16-bit unsigned (or float) image: its pixels are ") +
                     (b.depth() == CV_16S ? "signed 16-bit" : b.depth() == CV_32S ? "32-bit integers" : "of another type"));
    if (int(i) + 1 == r.alpha_band) continue;  // an alpha band's 65535 says nothing of the colours' bit depth
    double hi = 0;
    cv::minMaxLoc(b, nullptr, &hi);
    max_value = std::max(max_value, hi);
  }
  double scale = 1;
  if (!r.bands.empty() && r.bands[0].depth() == CV_16U) {
    int bits = 8;
    while (bits < 16 && max_value > std::ldexp(1.0, bits) - 1) ++bits;
    scale = 255.0 / (std::ldexp(1.0, bits) - 1);
  } else if (!r.bands.empty() && r.bands[0].depth() != CV_8U) {
    if (!std::isfinite(max_value)) fail(path, "a float image with non-finite values");
    scale = max_value <= 1.0 ? 255.0 : 255.0 / max_value;
  }
  std::vector<cv::Mat> bands;
  for (const cv::Mat& b : r.bands) {
    cv::Mat m;
    if (b.depth() == CV_8U) m = b;
    else b.convertTo(m, CV_8U, scale);
    bands.push_back(m);
  }
  if (opaque) *opaque = opaque_mask(r);
  cv::Mat out;
  const auto& c = r.rgb_bands;  // band 1 thrice for grey (+alpha)
  cv::merge(std::vector<cv::Mat>{bands[size_t(c[2])], bands[size_t(c[1])], bands[size_t(c[0])]}, out);  // -> BGR
  return out;
}

bool is_image_path(const std::string& path) {
  const std::string ext = lower_extension(path);
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff";
}

void write_image(const std::string& path, const cv::Mat& image) {
  if (image.empty()) fail(path, "refusing to write an empty image");
  const std::string ext = lower_extension(path);
  const char* driver = ext == ".png" ? "PNG" : (ext == ".jpg" || ext == ".jpeg") ? "JPEG"
                                                : (ext == ".tif" || ext == ".tiff") ? "GTiff" : nullptr;
  if (!driver) fail(path, "unsupported image extension (use .png, .jpg or .tif)");
  if (image.depth() != CV_8U && !(image.depth() == CV_16U && std::string(driver) != "JPEG"))
    fail(path, "images must be 8-bit (or 16-bit for PNG/TIFF)");
  const GeoRaster r = image_raster(path, image);
  write_atomically(path, [&](const std::string& tmp) { detail::write_with_driver(path, tmp, r, driver, nullptr); });
}

cv::Mat jpeg_round_trip(const cv::Mat& bgr, int quality) {
  if (bgr.empty() || bgr.type() != CV_8UC3) fail("jpeg_round_trip: expected an 8-bit colour image");
  if (quality < 1 || quality > 100) fail("JPEG quality must be 1-100, got " + std::to_string(quality));
  // Through GDAL's JPEG driver and an in-memory file, for the reason imgcodecs is not linked (above).
  const auto& g = detail::gdal();
  static std::atomic<unsigned> counter{0};
  const std::string path = "/vsimem/skyreg_jpeg_round_trip_" + std::to_string(counter++) + ".jpg";
  char** opts = g.CSLSetNameValue(nullptr, "QUALITY", std::to_string(quality).c_str());
  auto clean_up = [&] {
    g.CSLDestroy(opts);
    g.VSIUnlink(path.c_str());
    g.VSIUnlink((path + ".aux.xml").c_str());
  };
  cv::Mat out;
  try {
    detail::write_with_driver(path, path, image_raster(path, bgr), "JPEG", opts);
    out = read_image_bgr(path);
  } catch (...) {
    clean_up();
    throw;
  }
  clean_up();
  return out;
}

}  // namespace skyreg::io
