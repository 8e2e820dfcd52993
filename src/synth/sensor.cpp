#include "skyreg/synth/sensor.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/io/image.hpp"

namespace skyreg::synth {

bool SatelliteSensor::ideal() const {
  return blur_px == 0 && radiometry == 0 && gamma == 1 && gain_r == 1 && gain_g == 1 && gain_b == 1 &&
         noise == 0 && jpeg_quality == 0;
}

nlohmann::json SatelliteSensor::to_json() const {
  return {{"name", name},   {"blur_px", blur_px}, {"radiometry", radiometry},     {"gamma", gamma},
          {"gain_rgb", {gain_r, gain_g, gain_b}}, {"noise", noise}, {"jpeg_quality", jpeg_quality}};
}

SatelliteSensor satellite_sensor_by_name(const std::string& name) {
  SatelliteSensor s;
  s.name = name;
  if (name == "ideal") return s;
  if (name == "web") {
    s.blur_px = 0.5;
    s.radiometry = 0.08;
    s.gamma = 1.15;
    s.gain_r = 1.05, s.gain_g = 0.97, s.gain_b = 0.92;  // warmer than the rendering
    s.noise = 0.015;
    s.jpeg_quality = 85;
    return s;
  }
  fail("unknown satellite sensor '" + name + "' (use ideal or web)");
}

cv::Mat apply_satellite_sensor(const cv::Mat& bgr, const SatelliteSensor& s, uint64_t seed) {
  if (bgr.empty() || bgr.type() != CV_8UC3) fail("apply_satellite_sensor: expected an 8-bit colour image");
  if (s.ideal()) return bgr.clone();
  cv::RNG rng(seed * 0x2545F4914F6CDD1Dull + 11);
  cv::Mat img;
  bgr.convertTo(img, CV_32FC3, 1 / 255.0);
  if (s.radiometry > 0) {
    // A coarse random field, upsampled smoothly over the image: brightness common to the channels
    // plus a quarter as much per channel (acquisitions differ mostly in exposure, a little in colour).
    // About 14 cells across (fewer on images under 192 px, so a cell stays 16 px or more).
    const int cells = std::clamp(std::min(img.rows, img.cols) / 16, 1, 12), gw = cells + 2,
              gh = std::max(1, int(std::lround(double(cells) * img.rows / img.cols))) + 2;
    cv::Mat common(gh, gw, CV_32F), colour(gh, gw, CV_32FC3);
    rng.fill(common, cv::RNG::NORMAL, 0, s.radiometry);
    rng.fill(colour, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(s.radiometry / 4));
    cv::Mat field;
    cv::merge(std::vector<cv::Mat>{common, common, common}, field);
    field += colour;
    cv::resize(field, field, img.size(), 0, 0, cv::INTER_CUBIC);
    cv::exp(field, field);
    img = img.mul(field);
  }
  if (s.gamma != 1) cv::pow(cv::max(img, 0.0), s.gamma, img);
  img = img.mul(cv::Scalar(s.gain_b, s.gain_g, s.gain_r));
  if (s.blur_px > 0) cv::GaussianBlur(img, img, cv::Size(0, 0), s.blur_px);
  if (s.noise > 0) {
    cv::Mat n(img.size(), CV_32FC3);
    rng.fill(n, cv::RNG::NORMAL, cv::Scalar::all(0), cv::Scalar::all(s.noise));
    img += n;
  }
  cv::Mat out;
  img.convertTo(out, CV_8UC3, 255);  // saturates
  if (s.jpeg_quality > 0) out = io::jpeg_round_trip(out, s.jpeg_quality);
  return out;
}

}  // namespace skyreg::synth
