// HardTFeat against the authors' own network (tests/data/hardtfeat/, made by
// tests/reference/make_hardtfeat_fixture.py; measured: within 3.2e-7 of theirs), the patch cutter
// against known answers, and sift-hardtfeat's rotation invariance.
#include <gtest/gtest.h>

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/features/hardtfeat.hpp"
#include "skyreg/features/learned_detectors.hpp"
#include "skyreg/features/patches.hpp"
#include "skyreg/io/npy.hpp"
#include "skyreg/model/tensor_io.hpp"

using namespace skyreg;
using namespace skyreg::features;

namespace {
const std::string kData = std::string(SKYREG_TEST_DATA) + "/hardtfeat/";
const std::string kWeights = std::string(SKYREG_SOURCE_DIR) + "/models/hardtfeat/hardtfeat.pth";

TEST(HardTFeat, MatchesTheAuthorsNetwork) {
  const HardTFeat net(kWeights);
  const torch::Tensor patches = model::to_tensor(io::read_npy(kData + "patches.npy"));
  const torch::Tensor want = model::to_tensor(io::read_npy(kData + "descriptors.npy"));
  const torch::Tensor got = net.describe(patches);
  ASSERT_EQ(got.sizes(), want.sizes());
  EXPECT_LT((got - want).abs().max().item<double>(), 1e-5);
  EXPECT_LT(((got * got).sum(1) - 1).abs().max().item<double>(), 1e-5);
  // Per-patch normalisation: a patch's descriptor does not change with its brightness or contrast.
  EXPECT_LT((net.describe(patches * 0.25 + 9) - got).abs().max().item<double>(), 1e-4);
}

TEST(HardTFeat, RefusesWeightsThatAreNotHardTFeat) {
  const std::string aliked = std::string(SKYREG_SOURCE_DIR) + "/models/aliked/aliked-t16.pth";
  try {
    HardTFeat net(aliked);
    FAIL() << "accepted " << aliked;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not HardTFeat weights"), std::string::npos) << e.what();
  }
  EXPECT_THROW(HardTFeat(kWeights).describe(torch::zeros({2, 1, 16, 16})), Error);
}

// On a linear image, bilinear sampling (and every cv::pyrDown level, away from the border) is exact,
// but for cv::warpAffine's positions, rounded to 1/32 pixel of the level sampled.
TEST(OrientedPatches, SampleTheTurnedAndScaledSquareAroundTheKeypoint) {
  cv::Mat img(200, 240, CV_32F);
  for (int v = 0; v < img.rows; ++v)
    for (int u = 0; u < img.cols; ++u) img.at<float>(v, u) = float(3 * u + 2 * v + 10);
  for (const double magnification : {3.0, 6.0, 13.0}) {  // pyramid levels 0, 1 and 2 for side 8, size 2
    const cv::KeyPoint k(120.3f, 97.6f, 2.f, 30.f);
    const int side = 8;
    const cv::Mat p = oriented_patches(img, {k}, side, magnification);
    ASSERT_EQ(p.rows, 1);
    ASSERT_EQ(p.cols, side * side);
    const double h = magnification * k.size, a = 30 * M_PI / 180;
    for (int i = 0; i < side; ++i)
      for (int j = 0; j < side; ++j) {
        const double x = (2.0 * j + 1) / side - 1, y = (2.0 * i + 1) / side - 1;
        const double u = k.pt.x + h * (std::cos(a) * x - std::sin(a) * y), v = k.pt.y + h * (std::sin(a) * x + std::cos(a) * y);
        EXPECT_NEAR(p.at<float>(0, i * side + j), 3 * u + 2 * v + 10, 0.4) << magnification << " " << i << " " << j;
      }
  }
  EXPECT_THROW(oriented_patches(img, {cv::KeyPoint(5, 5, 0.f)}, 8, 6), Error);
}

// A textured image and the same image turned a quarter turn: the same keypoints, the same patches
// (their angles turn with the image), so the descriptors match the right keypoints. Measured: 312 of
// 314 keypoints matched, 287 of them right (with the patch turned the wrong way: 80 of 291).
TEST(SiftHardTFeat, DescriptorsDoNotChangeWhenTheImageTurns) {
  cv::RNG rng(20261221);
  cv::Mat bgr(240, 320, CV_8UC3, cv::Scalar(90, 110, 100));
  for (int i = 0; i < 120; ++i) {
    const cv::Scalar colour(rng.uniform(0, 256), rng.uniform(0, 256), rng.uniform(0, 256));
    const cv::Point c(rng.uniform(0, 320), rng.uniform(0, 240));
    if (i % 2)
      cv::circle(bgr, c, rng.uniform(2, 14), colour, cv::FILLED, cv::LINE_AA);
    else
      cv::rectangle(bgr, cv::Rect(c, cv::Size(rng.uniform(3, 30), rng.uniform(3, 20))), colour, cv::FILLED);
  }
  cv::GaussianBlur(bgr, bgr, cv::Size(3, 3), 0.8);
  cv::Mat turned;
  cv::rotate(bgr, turned, cv::ROTATE_90_CLOCKWISE);  // (x, y) -> (H - 1 - y, x)
  const HardTFeat& net = shared_hardtfeat();
  const match::Features a = sift_hardtfeat_features(net, bgr, cv::Mat(), 0), b = sift_hardtfeat_features(net, turned, cv::Mat(), 0);
  ASSERT_GT(a.keypoints.size(), 100u);
  ASSERT_EQ(a.descriptors.rows, int(a.keypoints.size()));
  ASSERT_EQ(a.descriptors.cols, HardTFeat::kDimension);
  int correct = 0, matched = 0;
  for (int i = 0; i < a.descriptors.rows; ++i) {
    int best = -1;
    double best_d = 1e9;
    for (int j = 0; j < b.descriptors.rows; ++j) {
      const double d = cv::norm(a.descriptors.row(i), b.descriptors.row(j));
      if (d < best_d) best_d = d, best = j;
    }
    if (best_d > 0.6) continue;  // (unit vectors: 0.6 is a close pair)
    ++matched;
    const cv::Point2f want(float(bgr.rows - 1) - a.keypoints[size_t(i)].pt.y, a.keypoints[size_t(i)].pt.x);
    if (cv::norm(b.keypoints[size_t(best)].pt - want) < 2) ++correct;
  }
  EXPECT_GT(matched, int(a.keypoints.size()) / 2);
  EXPECT_GT(correct, 0.8 * matched) << correct << " of " << matched;
}

TEST(SiftHardTFeat, KeepsOnlyKeypointsInsideTheMaskAndTheCap) {
  cv::Mat bgr(120, 160, CV_8UC3);
  cv::randu(bgr, 0, 255);
  cv::GaussianBlur(bgr, bgr, cv::Size(5, 5), 1.5);
  cv::Mat mask(bgr.size(), CV_8U, cv::Scalar(0));
  mask.colRange(0, 80).setTo(255);
  const match::Features f = sift_hardtfeat_features(shared_hardtfeat(), bgr, mask, 0);
  ASSERT_GT(f.keypoints.size(), 5u);
  for (const cv::KeyPoint& k : f.keypoints) EXPECT_LT(k.pt.x, 80.5f);
  EXPECT_LE(sift_hardtfeat_features(shared_hardtfeat(), bgr, cv::Mat(), 10).keypoints.size(), 12u);
}

}  // namespace
