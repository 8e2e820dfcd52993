// ALIKED against the authors' own outputs (tests/data/aliked/, made by
// tests/reference/make_aliked_fixture.py with their code and torchvision's compiled deform_conv2d).
// Measured: the deepest block within 6.1e-6, score maps 1.8e-6, keypoints 7.6e-6 px, descriptors
// 1.2e-6 of theirs; the tolerances leave about 10x of that.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/features/aliked.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/model/tensor_io.hpp"

using namespace skyreg;
using namespace skyreg::features;

namespace {
const std::string kData = std::string(SKYREG_TEST_DATA) + "/aliked/";
const std::string kModels = std::string(SKYREG_SOURCE_DIR) + "/models/aliked/";

torch::Tensor rgb_tensor(const std::string& png) {
  cv::Mat bgr = io::read_image_bgr(png), rgb;
  EXPECT_FALSE(bgr.empty()) << png;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return torch::from_blob(rgb.data, {rgb.rows, rgb.cols, 3}, torch::kUInt8).permute({2, 0, 1}).unsqueeze(0).to(torch::kFloat32) /
         255.0;
}

double max_abs(const torch::Tensor& a, const torch::Tensor& b) {
  EXPECT_EQ(a.sizes(), b.sizes());
  if (a.sizes() != b.sizes()) return 1e30;
  return a.numel() ? (a - b).abs().max().item<double>() : 0.0;
}

struct Case {
  std::string variant, image;
};

class AlikedParity : public testing::TestWithParam<Case> {};

TEST_P(AlikedParity, MatchesTheAuthorsCode) {
  const Case c = GetParam();
  const io::NpzReader ref(kData + c.variant + "_" + c.image + ".npz");
  const auto get = [&](const char* k) { return model::to_tensor(ref.read(k)); };
  const Aliked net(kModels + c.variant + ".pth");
  const AlikedDense d = net.dense(rgb_tensor(kData + "image_" + c.image + ".png"));

  EXPECT_LT(max_abs(d.x4[0], get("x4")), 1e-4);
  EXPECT_LT(max_abs(d.score_map[0][0], get("score_map")), 1e-5);
  const torch::Tensor yx = get("sample_yx");
  const torch::Tensor samples = net.feature_map(d)[0].index({torch::indexing::Slice(), yx.select(1, 0), yx.select(1, 1)}).t();
  EXPECT_LT(max_abs(samples, get("feature_samples")), 1e-5);

  // Threshold mode: the same keypoints in the same order, positions, scores, descriptors.
  const AlikedKeypoints k = net.detect(d.score_map, {});
  ASSERT_GT(k.xy.size(0), 0);
  EXPECT_LT(max_abs(k.xy, get("keypoints")), 1e-4);
  EXPECT_LT(max_abs(k.scores, get("scores")), 1e-5);
  EXPECT_LT(max_abs(k.dispersity, get("dispersity")), 1e-4);
  const torch::Tensor desc = net.describe(d, k.xy);
  EXPECT_LT(max_abs(desc, get("descriptors")), 1e-5);
  EXPECT_GT((desc * get("descriptors")).sum(1).min().item<double>(), 0.9999);

  // Top-k mode (64: includes weak peaks and, on these small images, zero-score pixels).
  AlikedDetectOptions top;
  top.top_k = 64;
  const AlikedKeypoints t = net.detect(d.score_map, top);
  const torch::Tensor want = get("topk_keypoints");
  ASSERT_EQ(t.xy.size(0), want.size(0));
  // Past the last peak topk takes suppressed (zero) pixels, in no defined order: compare the peaks.
  AlikedDetectOptions any_peak;
  any_peak.score_threshold = 1e-9f;
  any_peak.n_limit = 0;
  const int64_t peaks = std::min<int64_t>(64, net.detect(d.score_map, any_peak).xy.size(0));
  EXPECT_LT(max_abs(t.xy.narrow(0, 0, peaks), want.narrow(0, 0, peaks)), 1e-4);
  EXPECT_LT(max_abs(net.describe(d, want), get("topk_descriptors")), 1e-5);
}

INSTANTIATE_TEST_SUITE_P(Fixture, AlikedParity,
                         testing::Values(Case{"aliked-t16", "128x96"}, Case{"aliked-t16", "120x90"},
                                         Case{"aliked-n16", "128x96"}, Case{"aliked-n16", "120x90"},
                                         Case{"aliked-n16rot", "128x96"}, Case{"aliked-n16rot", "120x90"}),
                         [](const testing::TestParamInfo<Case>& i) {
                           std::string n = i.param.variant + "_" + i.param.image;
                           for (char& ch : n)
                             if (!isalnum(static_cast<unsigned char>(ch))) ch = '_';
                           return n;
                         });

TEST(Aliked, AllowedMaskKeepsOnlyPeaksInside) {
  const Aliked net(kModels + "aliked-t16.pth");
  const AlikedDense d = net.dense(rgb_tensor(kData + "image_128x96.png"));
  torch::Tensor allowed = torch::zeros({96, 128}, torch::kBool);
  allowed.narrow(1, 0, 64).fill_(true);  // the left half
  const AlikedKeypoints all = net.detect(d.score_map, {}), left = net.detect(d.score_map, {}, allowed);
  ASSERT_GT(left.xy.size(0), 0);
  EXPECT_LT(left.xy.size(0), all.xy.size(0));
  EXPECT_LT(left.xy.select(1, 0).max().item<float>(), 64 + 2.0f);  // the soft argmax moves at most 2 px
}

TEST(Aliked, RefusesWeightsThatAreNotAliked) {
  const std::string mast3r = std::string(SKYREG_TEST_DATA) + "/mast3r_tiny/weights.safetensors";
  try {
    Aliked net(mast3r);
    FAIL() << "accepted " << mast3r;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not ALIKED weights"), std::string::npos) << e.what();
  }
}

}  // namespace
