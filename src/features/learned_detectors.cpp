#include "skyreg/features/learned_detectors.hpp"

#include <dlfcn.h>

#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <mutex>

#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/features/aliked.hpp"
#include "skyreg/features/hardtfeat.hpp"
#include "skyreg/features/patches.hpp"
#include "skyreg/model/runner.hpp"

namespace skyreg::features {

std::string models_dir() {
  if (const char* env = std::getenv("SKYREG_MODELS"); env && *env) return env;
  // An installed plugin (in lib/skyreg/): share/skyreg/models beside it, wherever the prefix was
  // moved, when it holds the weights' folders. The build tree's plugin: the source tree's, even with
  // an installed copy two folders up.
  Dl_info self{};
  if (dladdr(reinterpret_cast<void*>(&models_dir), &self) && self.dli_fname) {
    namespace fs = std::filesystem;
    std::error_code ec;
    const fs::path file = fs::weakly_canonical(self.dli_fname, ec);
    const fs::path installed = (file.parent_path() / SKYREG_MODELS_FROM_LIB).lexically_normal();
    std::error_code built_ec, dir_ec;
    if (!ec && file.is_absolute() && file != fs::weakly_canonical(SKYREG_PLUGIN_BUILT_FILE, built_ec) &&
        fs::is_directory(installed / "aliked", dir_ec))
      return installed.string();
  }
  return SKYREG_MODELS_DIR;
}

namespace {
// The weights file of a detector in the table, checked to exist.
std::string weights_path(const std::string& name) {
  for (const LearnedDetectorInfo& d : kLearnedDetectors)
    if (d.name == name) {
      const std::filesystem::path path = std::filesystem::path(models_dir()) / d.weights;
      if (!std::filesystem::is_regular_file(path))
        fail(name + " needs its weights at " + path.string() + " (set SKYREG_MODELS to the folder holding " +
             path.parent_path().filename().string() + "/)");
      return path.string();
    }
  fail("unknown learned detector '" + name + "'");
}

// What every learned detector takes: an 8-bit BGR image and, if given, an 8-bit mask of its size.
void check_detector_input(const std::string& who, const cv::Mat& bgr, const cv::Mat& mask) {
  if (bgr.empty() || bgr.type() != CV_8UC3) fail(who + " takes an 8-bit 3-channel image");
  if (!mask.empty() && (mask.size() != bgr.size() || mask.type() != CV_8U))
    fail("a detection mask must be 8-bit and of the image's size");
}

// One network of type Net per name and process, made on first use.
template <class Net>
const Net& shared_network(const std::string& name) {
  static std::mutex lock;
  static std::map<std::string, std::unique_ptr<Net>> nets;
  const std::lock_guard<std::mutex> hold(lock);
  auto it = nets.find(name);
  if (it != nets.end()) return *it->second;
  const std::string path = weights_path(name);
  // Every core (Debian's libtorch starts with one thread here: ALIKED on 512x384 took 0.37 s, 0.20 on two).
  model::set_torch_threads(0);
  return *nets.emplace(name, std::make_unique<Net>(path)).first->second;
}
}  // namespace

const Aliked& shared_aliked(const std::string& name) {
  if (name.rfind("aliked-", 0) != 0) fail("unknown ALIKED variant '" + name + "'");
  return shared_network<Aliked>(name);
}

const HardTFeat& shared_hardtfeat() { return shared_network<HardTFeat>("sift-hardtfeat"); }

match::Features aliked_features(const Aliked& net, const cv::Mat& bgr, const cv::Mat& mask, int cap) {
  check_detector_input("ALIKED", bgr, mask);
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  const torch::Tensor image =
      torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8).permute({2, 0, 1}).unsqueeze(0).to(torch::kFloat32) / 255.0;
  const AlikedDense d = net.dense(image);
  torch::Tensor allowed;
  if (!mask.empty()) {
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

match::Features sift_hardtfeat_features(const HardTFeat& net, const cv::Mat& bgr, const cv::Mat& mask, int cap) {
  check_detector_input("sift-hardtfeat", bgr, mask);
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  match::Features f;
  match::sift_detector(cap)->detect(gray, f.keypoints, mask);
  const int side = HardTFeat::kPatchSize;
  cv::Mat patches = oriented_patches(gray, f.keypoints, side, kPatchMagnification);
  const int64_t n = int64_t(f.keypoints.size());
  const torch::Tensor desc =
      net.describe(torch::from_blob(patches.data, {n, 1, side, side}, torch::kFloat32)).contiguous();
  f.descriptors = cv::Mat(int(n), HardTFeat::kDimension, CV_32F);
  if (n) std::memcpy(f.descriptors.data, desc.data_ptr<float>(), size_t(desc.numel()) * sizeof(float));
  return f;
}

match::Features detect_learned(const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap) {
  if (name == "sift-hardtfeat") return sift_hardtfeat_features(shared_hardtfeat(), bgr, mask, cap);
  return aliked_features(shared_aliked(name), bgr, mask, cap);
}

}  // namespace skyreg::features
