#pragma once
// The learned detectors as match's registered detectors (MatchOptions::detector) on an 8-bit BGR
// image: ALIKED's shipped variants (weights in models/aliked/), and SIFT keypoints described by
// HardTFeat (models/hardtfeat/); or the same folders under $SKYREG_MODELS.
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "skyreg/features/detector_table.hpp"
#include "skyreg/match/homography.hpp"

namespace skyreg::features {

class Aliked;
class HardTFeat;

// $SKYREG_MODELS if set; else an installed skyreg's share/skyreg/models (found from the library
// file this code is in); else the models/ folder of the source tree this was built from.
std::string models_dir();

// One network per variant and process, loaded on first use (thread-safe). Throws skyreg::Error for
// an unknown name or a missing weights file, naming it.
const Aliked& shared_aliked(const std::string& name);
// Keypoints (score threshold 0.2, the authors' default; the strongest `cap`, 0: all), where `mask`
// is non-zero if given, with unit-length float descriptors. KeyPoint: response = score, angle 0,
// size kKeypointSize (ALIKED has no scale).
match::Features aliked_features(const Aliked& net, const cv::Mat& bgr, const cv::Mat& mask, int cap);
constexpr float kKeypointSize = 8.f;
// HardTFeat's network, loaded on first use (thread-safe); throws skyreg::Error naming a missing file.
const HardTFeat& shared_hardtfeat();
// SIFT's keypoints (match::sift_detector: the strongest `cap`, where `mask` is non-zero), each
// described by HardTFeat on a 32x32 patch of half-width kPatchMagnification x its size, turned to
// its orientation (oriented_patches). 6 x size: the authors' use with OpenCV's SIFT (their
// SIFT-AffNet-HardNet example's mrSize; the weights' notes measured it with it).
match::Features sift_hardtfeat_features(const HardTFeat& net, const cv::Mat& bgr, const cv::Mat& mask, int cap);
constexpr double kPatchMagnification = 6.0;
// The named detector (aliked_features with its variant, or sift_hardtfeat_features): the torch
// plugin's entry, and what a program linked with skyreg_features gives
// register_learned_detectors_with (detector_table.hpp).
match::Features detect_learned(const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap);

}  // namespace skyreg::features
