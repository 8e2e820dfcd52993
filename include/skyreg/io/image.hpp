#pragma once
// Image files (through GDAL's drivers), with errors that name the file.
#include <string>

#include <opencv2/core.hpp>

namespace skyreg::io {

// 8-bit BGR (OpenCV order) image; throws skyreg::Error for a missing or undecodable file.
cv::Mat read_image_bgr(const std::string& path);
// A photo's file by its name: .png, .jpg, .jpeg, .tif, .tiff, in any case (folders of queries).
bool is_image_path(const std::string& path);
// Writes a PNG, JPEG or TIFF by the extension, atomically.
void write_image(const std::string& path, const cv::Mat& image);
// The 8-bit BGR image after JPEG compression at `quality` (1-100) and decompression, in memory.
cv::Mat jpeg_round_trip(const cv::Mat& bgr, int quality);

}  // namespace skyreg::io
