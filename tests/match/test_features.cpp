// Query features over vertical stretches: a drone's view of the ground is foreshortened along the
// image's vertical axis, and detecting on the query stretched back recovers matches to a nadir view.
#include <gtest/gtest.h>

#include <opencv2/features2d.hpp>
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

namespace {
// SIFT with every keypoint's orientation set to 0 before its descriptor: a detector whose
// descriptors, like ALIKED's, change with the image's rotation.
match::Features upright_sift(const cv::Mat& bgr, const cv::Mat& mask, int cap) {
  match::Features f;
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  const cv::Ptr<cv::SIFT> sift = cv::SIFT::create(cap, 3, 0.01);
  sift->detect(gray, f.keypoints, mask);
  for (cv::KeyPoint& k : f.keypoints) k.angle = 0;
  sift->compute(gray, f.keypoints, f.descriptors);
  return f;
}
}  // namespace

TEST(RegisteredDetectors, ChooseTheQueryTurnsAndAreNamedInTheUnknownDetectorError) {
  match::register_detector("test-upright", {&upright_sift, 30});
  match::MatchOptions o;
  EXPECT_EQ(match::query_rotations(o), std::vector<double>{0.0});  // SIFT: rotation invariant
  o.detector = "test-upright";
  EXPECT_EQ(match::query_rotations(o), (std::vector<double>{0, 60, 120, 180, 240, 300}));
  o.heading_prior_deg = 75;  // the view looks east-north-east: turning it by 75 puts north up
  EXPECT_EQ(match::query_rotations(o), std::vector<double>{75.0});
  o.query_rotations_deg = {10, 20};
  EXPECT_EQ(match::query_rotations(o), (std::vector<double>{10, 20}));
  EXPECT_FALSE(match::has_untilted_copy(o));
  o.query_rotations_deg = {0, 20};
  EXPECT_TRUE(match::has_untilted_copy(o));
  EXPECT_TRUE(match::uses_mutual_matching(o));
  o.matching = "ratio";
  EXPECT_FALSE(match::uses_mutual_matching(o));
  o.matching = "nearest";
  EXPECT_THROW(match::uses_mutual_matching(o), Error);
  o.detector = "surf";
  try {
    match::detect_features(texture(64, 1), o);
    FAIL() << "an unknown detector was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("test-upright"), std::string::npos) << e.what();
  }
}

// The query is the reference turned a quarter anticlockwise. An upright-only detector finds it only
// on the copy turned back, and the keypoints found there come back at the query's own pixels.
TEST(RegisteredDetectors, ATurnedCopyOfTheQueryRecoversAnUprightOnlyDetectorsMatches) {
  match::register_detector("test-upright", {&upright_sift, 30});
  const cv::Mat ref = texture(320, 5);
  cv::Mat query;
  cv::rotate(ref, query, cv::ROTATE_90_COUNTERCLOCKWISE);  // query (x, y) = reference (319 - y, x)
  const auto correct = [&](const match::Matches& m) {
    int n = 0;
    for (size_t i = 0; i < m.query.size(); ++i)
      n += std::hypot(319 - m.query[i].y - m.ref[i].x, m.query[i].x - m.ref[i].y) < 2.0;
    return n;
  };
  match::MatchOptions o;
  o.detector = "test-upright";
  o.query_tilts = {1.0};
  o.query_rotations_deg = {0};
  const match::Features fr = match::detect_reference_features(ref, o);
  const int unturned = correct(match::match_features(match::detect_query_features(query, o), fr, o));
  o.query_rotations_deg = {90};
  const match::Features fq = match::detect_query_features(query, o);
  const match::Matches turned = match::match_features(fq, fr, o);
  EXPECT_GT(correct(turned), 150);
  EXPECT_GT(correct(turned), 0.8 * double(turned.query.size()));
  EXPECT_LT(unturned, correct(turned) / 10 + 5);
  for (const cv::KeyPoint& k : fq.keypoints) {
    EXPECT_FLOAT_EQ(k.angle, 270.f);  // -90: the turn from the reference's upright keypoints to them
    EXPECT_GE(k.pt.x, -0.5f);
    EXPECT_LE(k.pt.x, query.cols - 0.5f);
  }
}

TEST(MutualMatches, KeepOnlyPairsThatAreEachOthersNearest) {
  match::Features q, r;
  for (int i = 0; i < 3; ++i) q.keypoints.emplace_back(float(i), 0.f, 1.f);
  for (int j = 0; j < 3; ++j) r.keypoints.emplace_back(float(10 + j), 0.f, 1.f);
  q.descriptors = (cv::Mat_<float>(3, 2) << 0, 0, 1, 0, 5, 5);
  r.descriptors = (cv::Mat_<float>(3, 2) << 0.1f, 0, 0.2f, 0, 5, 4);
  // q0 <-> r0 are each other's nearest; q1's nearest is r1 but r1's is q0; q2 <-> r2.
  match::MatchOptions o;
  o.matching = "mutual";
  const match::Matches m = match::match_features(q, r, o);
  ASSERT_EQ(m.query_index, (std::vector<int>{0, 2}));
  EXPECT_EQ(m.ref_index, (std::vector<int>{0, 2}));
  EXPECT_NEAR(m.ratio[0], 0.1 / 0.2, 1e-6);
  EXPECT_EQ(m.ref[1], cv::Point2f(12, 0));
}

namespace combinations {
// A combination's keypoints match only their own part's: q0 (part 0) is nearest to r1 (part 1)
// but pairs with r0, the nearest of its own part.
TEST(DetectorCombinations, MatchOnlyWithinEachPart) {
  EXPECT_EQ(match::detector_parts("sift+aliked-n16rot"), (std::vector<std::string>{"sift", "aliked-n16rot"}));
  EXPECT_EQ(match::detector_parts("orb"), std::vector<std::string>{"orb"});
  EXPECT_THROW(match::detector_parts("sift++orb"), Error);
  EXPECT_THROW(match::detector_parts("sift+"), Error);
  match::Features q, r;
  for (int i = 0; i < 4; ++i) q.keypoints.emplace_back(float(i), 0.f, 1.f);
  for (int j = 0; j < 4; ++j) r.keypoints.emplace_back(float(10 + j), 0.f, 1.f);
  q.part = {0, 0, 1, 1};
  r.part = {0, 1, 1, 0};
  q.descriptors = (cv::Mat_<float>(4, 2) << 0, 0, 9, 9, 4, 4, -7, 3);
  r.descriptors = (cv::Mat_<float>(4, 2) << 1, 1, 0, 0.1f, 4, 4.2f, 9, 9);
  const std::vector<std::vector<cv::DMatch>> knn = match::knn_match(q, r, 2);
  ASSERT_EQ(knn.size(), 4u);
  for (size_t i = 0; i < 4; ++i) {
    ASSERT_EQ(knn[i].size(), 2u);
    for (const cv::DMatch& m : knn[i]) {
      EXPECT_EQ(m.queryIdx, int(i));
      EXPECT_EQ(r.part[size_t(m.trainIdx)], q.part[i]) << i;
    }
  }
  EXPECT_EQ(knn[0][0].trainIdx, 0);  // not r1, nearer but of the other part
  EXPECT_EQ(knn[1][0].trainIdx, 3);
  EXPECT_EQ(knn[2][0].trainIdx, 2);
  match::MatchOptions o;
  o.matching = "mutual";
  const match::Matches m = match::match_features(q, r, o);
  for (size_t k = 0; k < m.query_index.size(); ++k)
    EXPECT_EQ(q.part[size_t(m.query_index[k])], r.part[size_t(m.ref_index[k])]);
  const match::KnnBothWays both = match::knn_match_both_ways(q, r, 2, 1);
  ASSERT_EQ(both.train_to_query.size(), 4u);
  EXPECT_EQ(both.train_to_query[1][0].trainIdx, 2);  // r1 (part 1, (0, 0.1)): q2, not q0 (nearer, part 0)
  EXPECT_EQ(both.train_to_query[1][0].queryIdx, 1);
  // Each part by its own rule: part 0 (SIFT) the ratio test, part 1 (registered) mutual neighbours,
  // which q3 -> r1 fails (r1's nearest is q2) though it passes the ratio test (7.6 / 11.0).
  match::register_detector("test-upright", {&upright_sift, 30});
  match::MatchOptions mixed;
  mixed.detector = "sift+test-upright";
  EXPECT_EQ(match::mutual_matching_by_part(mixed), (std::vector<bool>{false, true}));
  const match::Matches by_rule = match::match_features(q, r, mixed);
  EXPECT_EQ(by_rule.query_index, (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(by_rule.ref_index, (std::vector<int>{0, 3, 2}));
  mixed.matching = "ratio";
  EXPECT_EQ(match::match_features(q, r, mixed).query_index, (std::vector<int>{0, 1, 2, 3}));
  match::Features single = q;
  single.part.clear();
  EXPECT_THROW(match::knn_match(single, r, 2), Error);
}

// "sift+sift": both parts detect the same keypoints; each query keypoint's match is in its own part.
TEST(DetectorCombinations, DetectEachPartAndRefuseBinaryDescriptors) {
  const cv::Mat img = texture(160, 3);
  match::MatchOptions o;
  const match::Features one = match::detect_features(img, o);
  o.detector = "sift+sift";
  const match::Features two = match::detect_features(img, o);
  ASSERT_EQ(two.keypoints.size(), 2 * one.keypoints.size());
  ASSERT_EQ(two.part.size(), two.keypoints.size());
  EXPECT_EQ(two.part.front(), 0);
  EXPECT_EQ(two.part.back(), 1);
  EXPECT_EQ(two.descriptors.rows, int(two.keypoints.size()));
  EXPECT_EQ(cv::norm(two.descriptors.rowRange(0, one.descriptors.rows), one.descriptors, cv::NORM_INF), 0);
  o.query_tilts = {1.0};
  const match::Matches m = match::match_features(match::detect_query_features(img, o), two, o);
  EXPECT_GT(m.query.size(), one.keypoints.size());  // (ratio test: keypoints of two orientations fail it)
  o.detector = "sift+orb";
  try {
    match::detect_features(img, o);
    FAIL() << "a binary detector was combined";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("orb's are binary"), std::string::npos) << e.what();
  }
  // Turns: the least rotation-invariant part's.
  match::register_detector("test-upright", {&upright_sift, 30});
  o.detector = "sift+test-upright";
  EXPECT_EQ(match::query_rotations(o), (std::vector<double>{0, 60, 120, 180, 240, 300}));
  EXPECT_TRUE(match::uses_mutual_matching(o));
  o.detector = "sift+akaze";
  EXPECT_FALSE(match::uses_mutual_matching(o));
}
}  // namespace combinations

// A homography that mirrors the ground or squeezes it onto a line is no drone's view: refused, where
// an oblique view's foreshortening is not.
TEST(Homography, AViewThatMirrorsOrSqueezesTheGroundIsRefused) {
  const cv::Point2d c(256, 192);
  EXPECT_EQ(match::implausible_homography(cv::Matx33d::eye(), c), "");
  // 0.4 px per query pixel, turned 30 degrees, with a perspective term of a ~45 degree oblique view.
  const double a = 30 * M_PI / 180;
  const cv::Matx33d oblique(0.4 * std::cos(a), -0.4 * std::sin(a), 100, 0.4 * std::sin(a), 0.4 * std::cos(a), 50, 0,
                            -0.0012, 1);
  EXPECT_EQ(match::implausible_homography(oblique, c), "");
  EXPECT_NE(match::implausible_homography(cv::Matx33d(-1, 0, 500, 0, 1, 0, 0, 0, 1), c).find("mirrors"), std::string::npos);
  const cv::Matx33d line(1, 0.98, 0, 1, 1, 0, 0, 0, 1);  // both axes onto nearly one direction
  EXPECT_NE(match::implausible_homography(line, c).find("squeezes"), std::string::npos);
}
