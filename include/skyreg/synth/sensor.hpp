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
  // Applied in this order:
  double radiometry = 0;      // sigma of a smooth log-brightness field (mosaicked acquisitions)
  double gamma = 1;           // tone curve and colour balance of the product's processing
  double gain_r = 1, gain_g = 1, gain_b = 1;
  double blur_px = 0;         // Gaussian sigma in output pixels (optics, resampling onto the grid)
  double noise = 0;           // per-pixel noise sigma, fraction of full scale
  int jpeg_quality = 0;       // 0: lossless; otherwise the quality the product is compressed at
  bool ideal() const;
  nlohmann::json to_json() const;
};

// ideal (the default: the rendering as it is) or web (a web-map tile such as Bing's; its effect on
// the methods is measured in docs/notes/web_reference.md). Throws skyreg::Error listing the names.
SatelliteSensor satellite_sensor_by_name(const std::string& name);

// The 8-bit BGR image as this sensor records it; deterministic in `seed`.
cv::Mat apply_satellite_sensor(const cv::Mat& bgr, const SatelliteSensor& sensor, uint64_t seed);

}  // namespace skyreg::synth
