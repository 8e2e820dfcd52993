#pragma once
// The learned detectors by name (torch-free, so the CLI can offer them without opening libtorch).
#include <array>
#include <string>

#include <opencv2/core.hpp>

#include "skyreg/match/homography.hpp"

namespace skyreg::features {

struct LearnedDetectorInfo {
  const char* name;           // as --detector takes it
  const char* weights;        // file under the models folder
  double upright_within_deg;  // match::RegisteredDetector::upright_within_deg
  bool mutual_matching;       // match::RegisteredDetector::mutual_matching
};

// How far from upright each still matches, from the rotation test in the weights' notes (hard
// pairs): n16 keeps 80% of its correct matches at 20 deg and 34% at 30; n16rot 78% at 20, 53% at 30.
// sift-hardtfeat: SIFT's keypoints, HardTFeat's descriptors of patches turned to SIFT's orientation,
// so as rotation-invariant as SIFT (0).
// Matching ("auto"): ALIKED by mutual neighbours (synth urban 42, query 0 at the right turn: 27-53
// right pairs of 130-350 against 0-5 by the ratio test); HardTFeat, a patch descriptor like SIFT's,
// by the ratio test (homography R@20 on urban 20261226 years: 20% against 15% mutual).
inline constexpr std::array<LearnedDetectorInfo, 4> kLearnedDetectors = {{
    {"aliked-n16", "aliked/aliked-n16.pth", 22.5, true},
    {"aliked-n16rot", "aliked/aliked-n16rot.pth", 30, true},
    {"aliked-t16", "aliked/aliked-t16.pth", 22.5, true},
    {"sift-hardtfeat", "hardtfeat/hardtfeat.pth", 0, false},
}};

// Registers every learned detector with the match module of the caller, each run by `detect`
// (the torch plugin's entry in the CLI, features::detect_learned in a program linked with it).
using LearnedDetect = match::Features (*)(const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap);
inline void register_learned_detectors_with(LearnedDetect detect) {
  for (const LearnedDetectorInfo& d : kLearnedDetectors)
    match::register_detector(d.name, {[detect, name = std::string(d.name)](const cv::Mat& bgr, const cv::Mat& mask,
                                                                          int cap) { return detect(name, bgr, mask, cap); },
                                      d.upright_within_deg, d.mutual_matching});
}

}  // namespace skyreg::features
