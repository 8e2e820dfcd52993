#pragma once
// The satellite reference's own imaging chain. A rendering is an ideal sensor; real references are
// web-map or archive products: resampled (blur), mosaicked from acquisitions of different dates
// (smooth brightness and colour changes), colour-processed, noisy and JPEG-compressed. The drone views
// are left ideal, so the gap between the two captures grows. Ground truth is never touched.
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

namespace skyreg::synth {

struct SatelliteSensor {
  std::string name = "ideal";
  double blur_px = 0;         // Gaussian sigma in output pixels (optics and resampling)
  double radiometry = 0;      // sigma of a smooth log-brightness field, about 12 cells across the image
  double gamma = 1;           // tone curve of the product's colour processing
  double gain_r = 1, gain_g = 1, gain_b = 1;
  double noise = 0;           // sensor noise sigma, fraction of full scale
  int jpeg_quality = 0;       // 0: lossless; otherwise the quality the product is compressed at
  bool ideal() const;
  nlohmann::json to_json() const;
};

// ideal (the default: the rendering as it is) or web (a web-map tile such as Bing's: measured in
// the README, it drops homography on urban from 50-77% to about 23% within 20 m, the level of the
// paper's homography baselines on the real Urban split). Throws skyreg::Error listing the names.
SatelliteSensor satellite_sensor_by_name(const std::string& name);

// The 8-bit BGR image as this sensor records it; deterministic in `seed`.
cv::Mat apply_satellite_sensor(const cv::Mat& bgr, const SatelliteSensor& sensor, uint64_t seed);

}  // namespace skyreg::synth
