#include "skyreg/features/learned_detectors.hpp"

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>

#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/features/aliked.hpp"
#include "skyreg/model/runner.hpp"

namespace skyreg::features {

std::string models_dir() {
  if (const char* env = std::getenv("SKYREG_MODELS"); env && *env) return env;
  return SKYREG_MODELS_DIR;
}

const Aliked& shared_aliked(const std::string& name) {
  static std::mutex lock;
  static std::map<std::string, std::unique_ptr<Aliked>> nets;
  const std::lock_guard<std::mutex> hold(lock);
  auto it = nets.find(name);
  if (it != nets.end()) return *it->second;
  for (const LearnedDetectorInfo& d : kLearnedDetectors)
    if (d.name == name) {
      const std::string path = (std::filesystem::path(models_dir()) / d.weights).string();
      if (!std::filesystem::is_regular_file(path))
        fail(name + " needs its weights at " + path + " (set SKYREG_MODELS to the folder holding aliked/)");
      // Every core (Debian's libtorch starts with one thread here: 512x384 took 0.37 s, 0.20 on two),
      // and the caching allocator (the network's full-size activations are tens of MB: reuse them).
      model::set_torch_threads(0);
      return *nets.emplace(name, std::make_unique<Aliked>(path)).first->second;
    }
  fail("unknown learned detector '" + name + "'");
}

match::Features aliked_features(const Aliked& net, const cv::Mat& bgr, const cv::Mat& mask, int cap) {
  if (bgr.empty() || bgr.type() != CV_8UC3) fail("ALIKED takes an 8-bit 3-channel image");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  const torch::Tensor image =
      torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8).permute({2, 0, 1}).unsqueeze(0).to(torch::kFloat32) / 255.0;
  const AlikedDense d = net.dense(image);
  torch::Tensor allowed;
  if (!mask.empty()) {
    if (mask.size() != bgr.size() || mask.type() != CV_8U) fail("a detection mask must be 8-bit and of the image's size");
    const cv::Mat m = mask.isContinuous() ? mask : mask.clone();
    allowed = torch::from_blob(m.data, {m.rows, m.cols}, torch::kUInt8).ne(0).clone();
  }
  AlikedDetectOptions o;
  o.n_limit = cap;  // the strongest, as the authors' n_limit
  const AlikedKeypoints k = net.detect(d.score_map, o, allowed);
  const torch::Tensor desc = net.describe(d, k.xy).contiguous();
  match::Features f;
  const int64_t n = k.xy.size(0);
  const torch::Tensor xy = k.xy.contiguous(), scores = k.scores.contiguous();
  const float* p = xy.data_ptr<float>();
  const float* s = scores.data_ptr<float>();
  f.keypoints.reserve(size_t(n));
  for (int64_t i = 0; i < n; ++i) f.keypoints.emplace_back(p[2 * i], p[2 * i + 1], kKeypointSize, 0.f, s[i]);
  f.descriptors = cv::Mat(int(n), int(desc.size(1)), CV_32F);
  if (n) std::memcpy(f.descriptors.data, desc.data_ptr<float>(), size_t(desc.numel()) * sizeof(float));
  return f;
}

match::Features detect_learned(const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap) {
  return aliked_features(shared_aliked(name), bgr, mask, cap);
}

}  // namespace skyreg::features
