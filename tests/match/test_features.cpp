// Query features over vertical stretches: a drone's view of the ground is foreshortened along the
// image's vertical axis, and detecting on the query stretched back recovers matches to a nadir view.
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/match/homography.hpp"

using namespace skyreg;

namespace {
// A nadir "reference": blurred random blobs, textured at several scales.
cv::Mat texture(int size, uint64_t seed) {
  cv::Mat img(size, size, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(img, img, cv::Size(0, 0), 2.0);
  for (int i = 0; i < 300; ++i)
    cv::circle(img, {rng.uniform(0, size), rng.uniform(0, size)}, rng.uniform(2, 12),
               cv::Scalar(rng.uniform(0, 255), rng.uniform(0, 255), rng.uniform(0, 255)), cv::FILLED);
  return img;
}

// Matches whose reference pixel is within 2 px of where the query pixel truly comes from.
int correct_matches(const match::Matches& m, double squeeze) {
  int n = 0;
  for (size_t i = 0; i < m.query.size(); ++i) {
    const double y_ref = (m.query[i].y + 0.5) * squeeze - 0.5;
    n += std::hypot(m.query[i].x - m.ref[i].x, y_ref - m.ref[i].y) < 2.0;
  }
  return n;
}
}  // namespace

TEST(QueryFeatures, AStretchedDetectionRecoversAForeshortenedView) {
  const cv::Mat ref = texture(384, 3);
  cv::Mat query;  // the reference squeezed 2.5x vertically, as the ground looks at a 24 degree pitch
  cv::resize(ref, query, cv::Size(384, 384 * 2 / 5), 0, 0, cv::INTER_AREA);
  const double squeeze = double(ref.rows) / query.rows;
  match::MatchOptions plain, tilted;
  plain.query_tilts = {1.0};
  tilted.query_tilts = {1.0, std::sqrt(2.0), 2.0};
  const match::Features fr = match::detect_features(ref, plain);
  const match::Matches mp = match::match_features(match::detect_query_features(query, plain), fr, 0.8);
  const match::Matches mt = match::match_features(match::detect_query_features(query, tilted), fr, 0.8);
  const int np = correct_matches(mp, squeeze), nt = correct_matches(mt, squeeze);
  std::printf("correct matches: %d with the image only, %d with stretches 1, 1.41, 2\n", np, nt);
  EXPECT_GT(nt, 2 * np + 20);
  for (const cv::Point2f& p : mt.query) {  // keypoints come back in the query's own pixels
    EXPECT_GE(p.y, -0.5f);
    EXPECT_LE(p.y, query.rows - 0.5f);
  }
}

TEST(QueryFeatures, TiltOneIsTheImageItselfAndBadTiltsAreRefused) {
  const cv::Mat img = texture(160, 5);
  match::MatchOptions o;
  o.query_tilts = {1.0};
  const match::Features a = match::detect_features(img, o), b = match::detect_query_features(img, o);
  ASSERT_EQ(a.keypoints.size(), b.keypoints.size());
  for (size_t i = 0; i < a.keypoints.size(); ++i) EXPECT_EQ(a.keypoints[i].pt, b.keypoints[i].pt);
  EXPECT_EQ(cv::norm(a.descriptors, b.descriptors, cv::NORM_INF), 0.0);
  for (const double bad : {0.5, 9.0, std::nan("")}) {
    o.query_tilts = {bad};
    EXPECT_THROW(match::detect_query_features(img, o), Error);
  }
  o.query_tilts = {};
  EXPECT_THROW(match::detect_query_features(img, o), Error);
}

// A large reference's keypoint cap grows with its area, so it keeps its keypoints as dense as a
// small one does instead of spreading a fixed number thinly over the whole scene. Queries (and
// their stretched copies) keep the fixed cap.
TEST(Features, AReferencesKeypointCapGrowsWithItsAreaAQuerysDoesNot) {
  match::MatchOptions o;
  o.max_features = 500;
  EXPECT_EQ(match::feature_cap(o, cv::Size(512, 384)), 500);
  EXPECT_EQ(match::feature_cap(o, cv::Size(1000, 1000)), 500);
  EXPECT_EQ(match::feature_cap(o, cv::Size(2000, 1000)), 1000);
  const cv::Mat small = texture(1000, 5);  // 1 Mpx, with many more than 500 keypoints
  cv::Mat large;
  cv::hconcat(small, texture(1000, 6), large);  // 2 Mpx
  // OpenCV's cap keeps the keypoints tied with the last one kept, hence the small margins.
  const size_t n_small = match::detect_reference_features(small, o).keypoints.size(),
               n_large = match::detect_reference_features(large, o).keypoints.size(),
               n_query = match::detect_features(large, o).keypoints.size();
  EXPECT_GE(n_small, 500u);
  EXPECT_LE(n_small, 510u);
  EXPECT_GE(n_large, 1000u);  // twice as many
  EXPECT_LE(n_large, 1020u);
  EXPECT_GE(n_query, 500u);   // a query of that size keeps the fixed cap
  EXPECT_LE(n_query, 510u);
  o.max_features = 0;  // no cap at all
  EXPECT_EQ(match::feature_cap(o, large.size()), 0);
  EXPECT_GT(match::detect_reference_features(large, o).keypoints.size(), 2000u);
}

// Every detector the homography baseline offers recovers a known homography between a texture and
// a rotated, scaled and foreshortened view of it, and keeps at most its keypoint cap (AKAZE has no
// cap of its own and ASIFT caps each affine view, so the cap is applied to the image's set).
TEST(Features, EveryDetectorRecoversAKnownHomographyAndKeepsItsCap) {
  const cv::Mat ref = texture(400, 11);
  // query pixel -> reference pixel: rotation 20 deg, scale 0.8, a mild perspective.
  const double c = std::cos(20 * M_PI / 180) * 0.8, s = std::sin(20 * M_PI / 180) * 0.8;
  const cv::Matx33d H(c, -s, 120, s, c, 20, 2e-4, 1e-4, 1);
  cv::Mat query;
  cv::warpPerspective(ref, query, cv::Mat(H), cv::Size(320, 320), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
  for (const char* detector : {"sift", "orb", "akaze", "asift"}) {
    SCOPED_TRACE(detector);
    match::MatchOptions o;
    o.detector = detector;
    o.query_tilts = {1.0};
    o.max_features = 1500;
    const match::HomographyResult r = match::estimate_homography(query, ref, o);
    ASSERT_TRUE(r.ok) << r.failure;
    EXPECT_GE(r.inliers, 50);
    double worst = 0;
    for (const cv::Point2d q : {cv::Point2d(0, 0), cv::Point2d(319, 0), cv::Point2d(0, 319), cv::Point2d(319, 319),
                                cv::Point2d(160, 160)}) {
      const cv::Vec3d a = H * cv::Vec3d(q.x, q.y, 1), b = r.H * cv::Vec3d(q.x, q.y, 1);
      worst = std::max(worst, std::hypot(a[0] / a[2] - b[0] / b[2], a[1] / a[2] - b[1] / b[2]));
    }
    EXPECT_LT(worst, 2.0);
    o.max_features = 200;  // far fewer than the texture has: the cap decides the count
    const match::Features f = match::detect_features(ref, o);
    EXPECT_GE(f.keypoints.size(), 200u);
    EXPECT_LE(f.keypoints.size(), 205u);
    EXPECT_EQ(f.descriptors.rows, int(f.keypoints.size()));
  }
}
