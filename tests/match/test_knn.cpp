// match::knn_match against cv::BFMatcher::knnMatch, the matcher it replaces: the same neighbours and
// bit-identical distances on SIFT descriptors of a real image, on random float descriptors, with
// exact ties, and at the edges (fewer train rows than k, empty input, binary descriptors).
#include <gtest/gtest.h>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/match/knn.hpp"

using namespace skyreg;

namespace {

std::vector<std::vector<cv::DMatch>> bf(const cv::Mat& q, const cv::Mat& t, int k, int norm = cv::NORM_L2) {
  std::vector<std::vector<cv::DMatch>> out;
  cv::BFMatcher(norm).knnMatch(q, t, out, k);
  return out;
}

// Every query's matches equal BFMatcher's, index for index and distance bit for bit.
void expect_same(const std::vector<std::vector<cv::DMatch>>& got, const std::vector<std::vector<cv::DMatch>>& want) {
  ASSERT_EQ(got.size(), want.size());
  int differ = 0;
  for (size_t i = 0; i < got.size(); ++i) {
    ASSERT_EQ(got[i].size(), want[i].size()) << "query " << i;
    for (size_t j = 0; j < got[i].size(); ++j) {
      EXPECT_EQ(got[i][j].queryIdx, want[i][j].queryIdx);
      differ += got[i][j].trainIdx != want[i][j].trainIdx || got[i][j].distance != want[i][j].distance;
    }
  }
  EXPECT_EQ(differ, 0);
}

// SIFT on a textured image and on the same image rotated and scaled (as a query against a tile).
std::pair<cv::Mat, cv::Mat> sift_pair() {
  cv::Mat noise(600, 800, CV_8UC1);
  cv::randu(noise, 0, 255);
  cv::Mat img;
  cv::GaussianBlur(noise, img, cv::Size(0, 0), 2.5);
  cv::normalize(img, img, 0, 255, cv::NORM_MINMAX);
  cv::Mat warped;
  cv::warpAffine(img, warped, cv::getRotationMatrix2D({400, 300}, 17, 0.8), img.size());
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(3000);
  std::vector<cv::KeyPoint> k1, k2;
  cv::Mat d1, d2;
  sift->detectAndCompute(img, cv::noArray(), k1, d1);
  sift->detectAndCompute(warped, cv::noArray(), k2, d2);
  return {d2, d1};
}

}  // namespace

TEST(KnnMatch, EqualsBFMatcherOnSiftDescriptors) {
  const auto [q, t] = sift_pair();
  ASSERT_GT(q.rows, 1000);
  ASSERT_GT(t.rows, 1000);
  for (const int k : {1, 2, 5}) expect_same(match::knn_match(q, t, k, false), bf(q, t, k));
}

TEST(KnnMatch, EqualsBFMatcherOnRandomFloatDescriptorsAndTies) {
  cv::Mat q(700, 128, CV_32F), t(2500, 128, CV_32F);
  cv::RNG rng(7);
  rng.fill(q, cv::RNG::UNIFORM, 0.0, 1.0);
  rng.fill(t, cv::RNG::UNIFORM, 0.0, 1.0);
  // Exact ties: train rows repeated further down, and a query equal to a train row (distance 0).
  t.row(3).copyTo(t.row(2000));
  t.row(17).copyTo(t.row(2400));
  t.row(3).copyTo(q.row(5));
  const auto got = match::knn_match(q, t, 2, false);
  expect_same(got, bf(q, t, 2));
  EXPECT_EQ(got[5][0].trainIdx, 3);  // the tie goes to the lower index, as BFMatcher's
  EXPECT_EQ(got[5][1].trainIdx, 2000);
  EXPECT_EQ(got[5][0].distance, 0.f);
}

TEST(KnnMatch, EdgesAndBinaryDescriptors) {
  cv::Mat q(10, 32, CV_32F), t(3, 32, CV_32F);
  cv::randu(q, 0, 1);
  cv::randu(t, 0, 1);
  const auto few = match::knn_match(q, t, 5, false);  // fewer train rows than k: all of them
  expect_same(few, bf(q, t, 5));
  EXPECT_EQ(few[0].size(), 3u);
  EXPECT_EQ(match::knn_match(q, cv::Mat(), 2, false).size(), 10u);
  EXPECT_TRUE(match::knn_match(cv::Mat(), t, 2, false).empty());
  EXPECT_THROW(match::knn_match(q, cv::Mat(3, 16, CV_32F, cv::Scalar(0)), 2, false), Error);
  EXPECT_THROW(match::knn_match(q, t, 0, false), Error);
  cv::Mat bq(50, 32, CV_8U), bt(80, 32, CV_8U);  // ORB-like: Hamming, as BFMatcher
  cv::randu(bq, 0, 256);
  cv::randu(bt, 0, 256);
  expect_same(match::knn_match(bq, bt, 2, true), bf(bq, bt, 2, cv::NORM_HAMMING));
}

// Both directions from one set of products: each what knn_match gives for that direction alone (and
// so BFMatcher's), across several query blocks, with ties, with fewer rows than k, and for binary
// descriptors.
TEST(KnnMatch, BothWaysEqualsEachDirectionAlone) {
  const auto [q, t] = sift_pair();
  match::KnnBothWays both = match::knn_match_both_ways(q, t, 2, 5, false);
  expect_same(both.query_to_train, bf(q, t, 2));
  expect_same(both.train_to_query, bf(t, q, 5));

  cv::Mat rq(2600, 128, CV_32F), rt(1500, 128, CV_32F);  // 2600 queries: three blocks of 1024
  cv::RNG rng(11);
  rng.fill(rq, cv::RNG::UNIFORM, 0.0, 1.0);
  rng.fill(rt, cv::RNG::UNIFORM, 0.0, 1.0);
  rq.row(4).copyTo(rq.row(2500));  // a train row's tie across blocks: the lower query index first
  rq.row(4).copyTo(rt.row(9));
  both = match::knn_match_both_ways(rq, rt, 2, 5, false);
  expect_same(both.query_to_train, bf(rq, rt, 2));
  expect_same(both.train_to_query, bf(rt, rq, 5));
  EXPECT_EQ(both.train_to_query[9][0].trainIdx, 4);
  EXPECT_EQ(both.train_to_query[9][1].trainIdx, 2500);

  cv::Mat fq(4, 32, CV_32F), ft(3, 32, CV_32F);
  cv::randu(fq, 0, 1);
  cv::randu(ft, 0, 1);
  both = match::knn_match_both_ways(fq, ft, 5, 5, false);
  expect_same(both.query_to_train, bf(fq, ft, 5));
  expect_same(both.train_to_query, bf(ft, fq, 5));
  EXPECT_EQ(both.train_to_query[0].size(), 4u);
  EXPECT_THROW(match::knn_match_both_ways(fq, ft, 2, 0, false), Error);

  cv::Mat bq(50, 32, CV_8U), bt(80, 32, CV_8U);
  cv::randu(bq, 0, 256);
  cv::randu(bt, 0, 256);
  both = match::knn_match_both_ways(bq, bt, 2, 5, true);
  expect_same(both.query_to_train, bf(bq, bt, 2, cv::NORM_HAMMING));
  expect_same(both.train_to_query, bf(bt, bq, 5, cv::NORM_HAMMING));
}
