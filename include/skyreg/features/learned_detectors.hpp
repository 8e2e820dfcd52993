#pragma once
// The learned detectors as match's registered detectors (MatchOptions::detector): ALIKED's shipped
// variants on an 8-bit BGR image, weights from models/aliked/ (or $SKYREG_MODELS/aliked/).
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "skyreg/features/detector_table.hpp"
#include "skyreg/match/homography.hpp"

namespace skyreg::features {

class Aliked;

// $SKYREG_MODELS if set, else the models/ folder of the source tree this was built from.
std::string models_dir();

// One network per variant and process, loaded on first use (thread-safe). Throws skyreg::Error for
// an unknown name or a missing weights file, naming it.
const Aliked& shared_aliked(const std::string& name);
// Keypoints (score threshold 0.2, the authors' default; the strongest `cap`, 0: all), where `mask`
// is non-zero if given, with unit-length float descriptors. KeyPoint: response = score, angle 0,
// size kKeypointSize (ALIKED has no scale).
match::Features aliked_features(const Aliked& net, const cv::Mat& bgr, const cv::Mat& mask, int cap);
constexpr float kKeypointSize = 8.f;
// aliked_features with the named variant: the torch plugin's entry, and what a program linked with
// skyreg_features gives register_learned_detectors_with (detector_table.hpp).
match::Features detect_learned(const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap);

}  // namespace skyreg::features
