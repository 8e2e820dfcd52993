#pragma once
// Image files (through GDAL's drivers), with errors that name the file.
#include <string>

#include <opencv2/core.hpp>

namespace skyreg::io {

// 8-bit BGR (OpenCV order) image; throws skyreg::Error for a missing or undecodable file. With
// `opaque`: where the image has pixels (CV_8U, 255 = opaque) when it has an alpha band or a mask of
// its own (PNG/TIFF exports with transparent borders, undistorted photos); left empty when it has none.
cv::Mat read_image_bgr(const std::string& path, cv::Mat* opaque = nullptr);
// A photo's file by its name: .png, .jpg, .jpeg, .tif, .tiff, in any case (folders of queries).
bool is_image_path(const std::string& path);
// Writes a PNG, JPEG or TIFF by the extension, atomically.
void write_image(const std::string& path, const cv::Mat& image);
// The 8-bit BGR image after JPEG compression at `quality` (1-100) and decompression, in memory.
cv::Mat jpeg_round_trip(const cv::Mat& bgr, int quality);

}  // namespace skyreg::io
