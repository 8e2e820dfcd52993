#include "skyreg/match/homography.hpp"
#include "skyreg/match/knn.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <mutex>
#include <optional>
#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"

namespace skyreg::match {

namespace {
struct Registry {
  std::mutex lock;
  std::map<std::string, RegisteredDetector> detectors;
};
Registry& registry() {
  static Registry r;
  return r;
}
std::optional<RegisteredDetector> find_registered(const std::string& name) {
  Registry& r = registry();
  const std::lock_guard<std::mutex> hold(r.lock);
  const auto it = r.detectors.find(name);
  if (it == r.detectors.end()) return std::nullopt;
  return it->second;
}

// `cap`: keypoints kept, strongest first (0: all).
cv::Ptr<cv::Feature2D> make_detector(const MatchOptions& o, int cap, bool& binary) {
  binary = false;
  if (o.detector == "sift") return sift_detector(cap);
  if (o.detector == "asift") return cv::AffineFeature::create(sift_detector(cap <= 0 ? 0 : std::max(1, cap / 4)));
  if (o.detector == "akaze") {
    binary = true;
    return cv::AKAZE::create();
  }
  if (o.detector == "orb") {
    binary = true;
    return cv::ORB::create(cap);
  }
  std::string known = "sift, orb, akaze, asift";
  for (const std::string& n : registered_detectors()) known += ", " + n;
  fail("unknown detector '" + o.detector + "' (use " + known + ")");
}

}  // namespace

cv::Ptr<cv::Feature2D> sift_detector(int cap) {
  // A low contrast threshold: aerial imagery (and its haze) is low-contrast; the ratio test filters.
  return cv::SIFT::create(std::max(0, cap), 3, 0.01);
}

void register_detector(const std::string& name, RegisteredDetector d) {
  if (name.empty() || !d.detect) fail("a detector needs a name and a function");
  Registry& r = registry();
  const std::lock_guard<std::mutex> hold(r.lock);
  r.detectors[name] = std::move(d);
}

std::vector<std::string> registered_detectors() {
  Registry& r = registry();
  const std::lock_guard<std::mutex> hold(r.lock);
  std::vector<std::string> names;
  for (const auto& [n, d] : r.detectors) names.push_back(n);
  return names;
}

std::vector<std::string> detector_parts(const std::string& detector) {
  std::vector<std::string> parts;
  size_t begin = 0;
  while (true) {
    const size_t end = detector.find('+', begin);
    parts.push_back(detector.substr(begin, end == std::string::npos ? std::string::npos : end - begin));
    if (parts.back().empty()) fail("'" + detector + "' is not a detector nor a combination of them (a+b)");
    if (end == std::string::npos) return parts;
    begin = end + 1;
  }
}

std::vector<double> query_rotations(const MatchOptions& o) {
  if (!o.query_rotations_deg.empty()) return o.query_rotations_deg;
  double upright = 0;  // the least rotation-invariant part's (0: every part is invariant)
  for (const std::string& part : detector_parts(o.detector))
    if (const std::optional<RegisteredDetector> d = find_registered(part); d && d->upright_within_deg > 0)
      upright = upright > 0 ? std::min(upright, d->upright_within_deg) : d->upright_within_deg;
  if (!(upright > 0)) return {0.0};
  if (std::isfinite(o.heading_prior_deg)) return {o.heading_prior_deg};
  const int steps = int(std::ceil(360.0 / (2 * std::min(180.0, upright)) - 1e-9));
  std::vector<double> turns;
  for (int i = 0; i < steps; ++i) turns.push_back(360.0 * i / steps);
  return turns;
}

int feature_cap(const MatchOptions& o, cv::Size image) {
  if (o.max_features <= 0) return 0;  // no cap
  const double megapixels = double(image.width) * double(image.height) / 1e6;
  return int(std::min(double(std::numeric_limits<int>::max()), std::ceil(o.max_features * std::max(1.0, megapixels))));
}

namespace {
// The `cap` strongest keypoints and their descriptor rows, in their order. Those tied with the last
// one kept stay, as in SIFT's and ORB's own cap (cv::KeyPointsFilter::retainBest, which cannot be
// used here: it reorders the keypoints and knows nothing of their descriptors, and ASIFT's
// descriptors can only come from its own detection).
void keep_strongest(Features& f, int cap) {
  if (cap <= 0 || f.keypoints.size() <= size_t(cap)) return;
  std::vector<float> response(f.keypoints.size());
  for (size_t i = 0; i < response.size(); ++i) response[i] = f.keypoints[i].response;
  std::nth_element(response.begin(), response.begin() + (cap - 1), response.end(), std::greater<float>());
  const float weakest_kept = response[size_t(cap - 1)];
  std::vector<cv::KeyPoint> kept;
  cv::Mat rows;
  for (size_t i = 0; i < f.keypoints.size(); ++i)
    if (f.keypoints[i].response >= weakest_kept) {
      kept.push_back(f.keypoints[i]);
      rows.push_back(f.descriptors.row(int(i)));
    }
  f.keypoints = std::move(kept);
  f.descriptors = rows;
}

Features detect_combination(const cv::Mat& bgr, const MatchOptions& o, int cap, const cv::Mat& mask);

Features detect_with_cap(const cv::Mat& bgr, const MatchOptions& o, int cap, const cv::Mat& mask) {
  if (o.detector.find('+') != std::string::npos) return detect_combination(bgr, o, cap, mask);
  if (const std::optional<RegisteredDetector> d = find_registered(o.detector)) return d->detect(bgr, mask, cap);
  Features f;
  const cv::Ptr<cv::Feature2D> det = make_detector(o, cap, f.binary);
  cv::Mat gray;
  cv::cvtColor(bgr, gray, cv::COLOR_BGR2GRAY);
  det->detectAndCompute(gray, mask, f.keypoints, f.descriptors);  // an empty mask is no mask
  // AKAZE has no cap of its own, and ASIFT caps each of its affine views, not the image.
  if (o.detector == "akaze" || o.detector == "asift") keep_strongest(f, cap);
  return f;
}

// Each part as detected alone (each keeps `cap`), in the order named.
Features detect_combination(const cv::Mat& bgr, const MatchOptions& o, int cap, const cv::Mat& mask) {
  const std::vector<std::string> names = detector_parts(o.detector);
  std::vector<Features> parts;
  int width = 0;
  for (const std::string& name : names) {
    MatchOptions one = o;
    one.detector = name;
    parts.push_back(detect_with_cap(bgr, one, cap, mask));
    // Hamming distances of binary descriptors do not compare with float ones.
    if (parts.back().binary) fail("a combination of detectors takes float descriptors only: " + name + "'s are binary");
    width = std::max(width, parts.back().descriptors.cols);
  }
  Features all;
  size_t n = 0;
  for (const Features& f : parts) n += f.keypoints.size();
  all.descriptors = cv::Mat::zeros(int(n), width, CV_32F);
  for (size_t g = 0; g < parts.size(); ++g) {
    const Features& f = parts[g];
    if (!f.descriptors.empty())
      f.descriptors.convertTo(all.descriptors(cv::Rect(0, int(all.keypoints.size()), f.descriptors.cols, f.descriptors.rows)), CV_32F);
    all.keypoints.insert(all.keypoints.end(), f.keypoints.begin(), f.keypoints.end());
    all.part.insert(all.part.end(), f.keypoints.size(), int(g));
  }
  return all;
}
}  // namespace

Features detect_features(const cv::Mat& bgr, const MatchOptions& o, const cv::Mat& mask) {
  return detect_with_cap(bgr, o, o.max_features, mask);
}

Features detect_reference_features(const cv::Mat& bgr, const MatchOptions& o) {
  return detect_with_cap(bgr, o, feature_cap(o, bgr.size()), cv::Mat());
}

namespace {
bool no_turn(double r) { return std::fmod(r, 360.0) == 0; }

// `image` turned clockwise (on screen) by `deg` about its centre, on a canvas that holds all of it;
// `to_turned` maps its pixels there, `inside` marks the turned image's pixels (not the corners).
cv::Mat turned(const cv::Mat& image, double deg, cv::Matx23d& to_turned, cv::Mat& inside) {
  const double a = deg * M_PI / 180, c = std::abs(std::cos(a)), s = std::abs(std::sin(a));
  const int w = int(std::lround(image.cols * c + image.rows * s)), h = int(std::lround(image.cols * s + image.rows * c));
  const cv::Point2d centre((image.cols - 1) / 2.0, (image.rows - 1) / 2.0);
  cv::Mat m = cv::getRotationMatrix2D(centre, -deg, 1.0);  // OpenCV's angles turn anticlockwise
  m.at<double>(0, 2) += (w - 1) / 2.0 - centre.x;
  m.at<double>(1, 2) += (h - 1) / 2.0 - centre.y;
  to_turned = cv::Matx23d(m);
  cv::Mat out;
  cv::warpAffine(image, out, m, cv::Size(w, h), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  // No keypoints on the edge with the black corners (nor within a few pixels, where they mix in).
  cv::warpAffine(cv::Mat(image.size(), CV_8U, cv::Scalar(255)), inside, m, cv::Size(w, h), cv::INTER_NEAREST);
  cv::erode(inside, inside, cv::Mat(), cv::Point(-1, -1), 4);
  return out;
}
}  // namespace

bool has_untilted_copy(const MatchOptions& o) {
  const std::vector<double> turns = query_rotations(o);
  return std::find(o.query_tilts.begin(), o.query_tilts.end(), 1.0) != o.query_tilts.end() &&
         std::any_of(turns.begin(), turns.end(), no_turn);
}

Features detect_query_features(const cv::Mat& bgr, const MatchOptions& o, Features* untilted) {
  if (o.query_tilts.empty()) fail("no query tilts to detect on");
  const std::vector<double> turns = query_rotations(o);
  for (const double r : turns)
    if (!std::isfinite(r)) fail("a query rotation must be a finite number of degrees");
  Features all;
  std::vector<cv::Mat> descriptors;
  for (const double t : o.query_tilts) {
    if (!(t >= 1 && t <= 4)) fail("a query tilt must be between 1 and 4, got " + std::to_string(t));
    cv::Mat stretched = bgr;
    if (t != 1) cv::resize(bgr, stretched, cv::Size(bgr.cols, int(std::lround(bgr.rows * t))), 0, 0, cv::INTER_CUBIC);
    const double sy = double(bgr.rows) / stretched.rows;
    for (const double r : turns) {
      cv::Matx23d to_turned;
      cv::Mat inside;
      const bool turn = !no_turn(r);
      Features f = turn ? detect_features(turned(stretched, r, to_turned, inside), o, inside) : detect_features(stretched, o);
      if (t == 1 && !turn && untilted) *untilted = f;  // (the moves below round y, even at a stretch of 1)
      cv::Matx23d back;
      if (turn) cv::invertAffineTransform(to_turned, back);
      all.binary = f.binary;
      all.part.insert(all.part.end(), f.part.begin(), f.part.end());
      for (cv::KeyPoint k : f.keypoints) {
        if (turn) {
          const cv::Vec2d p = back * cv::Vec3d(k.pt.x, k.pt.y, 1);
          k.pt = cv::Point2f(float(p[0]), float(p[1]));
          k.angle = float(std::fmod(std::fmod(double(k.angle) - r, 360.0) + 360.0, 360.0));
        }
        k.pt.y = float((k.pt.y + 0.5) * sy - 0.5);  // pixel centres map to pixel centres
        all.keypoints.push_back(k);
      }
      if (!f.descriptors.empty()) descriptors.push_back(f.descriptors);
    }
  }
  if (!descriptors.empty()) cv::vconcat(descriptors, all.descriptors);
  return all;
}

double Features::distance(int i, const Features& other, int j) const {
  return cv::norm(descriptors.row(i), other.descriptors.row(j), binary ? cv::NORM_HAMMING : cv::NORM_L2);
}

Matches match_features(const Features& q, const Features& r, double ratio) {
  if (q.keypoints.size() < 2 || r.keypoints.size() < 2) return ratio_test_matches(q, r, {}, ratio);
  return ratio_test_matches(q, r, knn_match(q, r, 2), ratio);
}

namespace {
// The rows of `f` in part g.
std::vector<int> rows_of_part(const Features& f, int g) {
  std::vector<int> rows;
  for (size_t i = 0; i < f.part.size(); ++i)
    if (f.part[i] == g) rows.push_back(int(i));
  return rows;
}
cv::Mat gathered(const cv::Mat& m, const std::vector<int>& rows) {
  cv::Mat out(int(rows.size()), m.cols, m.type());
  for (size_t i = 0; i < rows.size(); ++i) m.row(rows[i]).copyTo(out.row(int(i)));
  return out;
}
// A part's neighbours (indices within the part) into `out`, indexed by the whole sets' rows.
void scatter(const std::vector<std::vector<cv::DMatch>>& knn, const std::vector<int>& from_rows, const std::vector<int>& to_rows,
             std::vector<std::vector<cv::DMatch>>& out) {
  for (size_t i = 0; i < knn.size(); ++i) {
    std::vector<cv::DMatch>& o = out[size_t(from_rows[i])];
    for (cv::DMatch m : knn[i]) {
      m.queryIdx = from_rows[size_t(m.queryIdx)];
      m.trainIdx = to_rows[size_t(m.trainIdx)];
      o.push_back(m);
    }
  }
}
int parts_of(const Features& q, const Features& t) {
  // (A set without keypoints has no parts either way.)
  const bool q_parts = !q.part.empty() || q.keypoints.empty(), t_parts = !t.part.empty() || t.keypoints.empty();
  if ((!q.keypoints.empty() && !t.keypoints.empty() && q_parts != t_parts) ||
      (!q.part.empty() && q.part.size() != q.keypoints.size()) || (!t.part.empty() && t.part.size() != t.keypoints.size()))
    fail("matching features of a combination of detectors with features of another detector");
  int n = 0;
  for (const int g : q.part) n = std::max(n, g + 1);
  for (const int g : t.part) n = std::max(n, g + 1);
  return n;
}
}  // namespace

std::vector<std::vector<cv::DMatch>> knn_match(const Features& q, const Features& t, int k) {
  const int parts = parts_of(q, t);
  if (parts == 0) return knn_match(q.descriptors, t.descriptors, k, q.binary);
  std::vector<std::vector<cv::DMatch>> out(q.keypoints.size());
  for (int g = 0; g < parts; ++g) {
    const std::vector<int> qr = rows_of_part(q, g), tr = rows_of_part(t, g);
    if (qr.empty() || tr.empty()) continue;
    scatter(knn_match(gathered(q.descriptors, qr), gathered(t.descriptors, tr), k, false), qr, tr, out);
  }
  return out;
}

KnnBothWays knn_match_both_ways(const Features& q, const Features& t, int k_query, int k_train) {
  const int parts = parts_of(q, t);
  if (parts == 0) return knn_match_both_ways(q.descriptors, t.descriptors, k_query, k_train, q.binary);
  KnnBothWays out;
  out.query_to_train.resize(q.keypoints.size());
  out.train_to_query.resize(t.keypoints.size());
  for (int g = 0; g < parts; ++g) {
    const std::vector<int> qr = rows_of_part(q, g), tr = rows_of_part(t, g);
    if (qr.empty() || tr.empty()) continue;
    const KnnBothWays b = knn_match_both_ways(gathered(q.descriptors, qr), gathered(t.descriptors, tr), k_query, k_train, false);
    scatter(b.query_to_train, qr, tr, out.query_to_train);
    scatter(b.train_to_query, tr, qr, out.train_to_query);
  }
  return out;
}

std::vector<bool> mutual_matching_by_part(const MatchOptions& o) {
  const std::vector<std::string> parts = detector_parts(o.detector);
  if (o.matching != "mutual" && o.matching != "ratio" && o.matching != "auto")
    fail("unknown matching '" + o.matching + "' (use ratio, mutual or auto)");
  std::vector<bool> mutual;
  for (const std::string& part : parts) {
    const std::optional<RegisteredDetector> d = o.matching == "auto" ? find_registered(part) : std::nullopt;
    mutual.push_back(o.matching == "mutual" || (d && d->mutual_matching));
  }
  return mutual;
}

bool uses_mutual_matching(const MatchOptions& o) {
  const std::vector<bool> by_part = mutual_matching_by_part(o);
  return std::find(by_part.begin(), by_part.end(), true) != by_part.end();
}

Matches match_features(const Features& q, const Features& r, const MatchOptions& o) {
  const std::vector<bool> by_part = mutual_matching_by_part(o);
  if (std::find(by_part.begin(), by_part.end(), true) == by_part.end()) return match_features(q, r, o.ratio);
  if (q.keypoints.size() < 2 || r.keypoints.size() < 2) return ratio_test_matches(q, r, {}, o.ratio);  // none
  return matches_by_rule(q, r, knn_match_both_ways(q, r, 2, 1), o);
}

Matches matches_by_rule(const Features& q, const Features& r, const KnnBothWays& both, const MatchOptions& o) {
  const std::vector<bool> by_part = mutual_matching_by_part(o);
  const bool all_mutual = std::find(by_part.begin(), by_part.end(), false) == by_part.end();
  const bool all_ratio = std::find(by_part.begin(), by_part.end(), true) == by_part.end();
  if (all_ratio) return ratio_test_matches(q, r, both.query_to_train, o.ratio);
  if (all_mutual) return mutual_matches(q, r, both.query_to_train, both.train_to_query);
  // Row by row: a mutual part's rows as mutual_matches, a ratio part's as ratio_test_matches.
  Matches mt;
  mt.query_keypoints = int(q.keypoints.size());
  mt.ref_keypoints = int(r.keypoints.size());
  for (const auto& m : both.query_to_train) {
    if (m.empty()) continue;
    const size_t i = size_t(m[0].queryIdx), j = size_t(m[0].trainIdx);
    if (mutual_for(by_part, q, int(i))) {
      if (j >= both.train_to_query.size() || both.train_to_query[j].empty() || both.train_to_query[j][0].trainIdx != int(i))
        continue;
    } else if (m.size() < 2 || !(m[0].distance < o.ratio * m[1].distance)) {
      continue;
    }
    mt.query.push_back(q.keypoints[i].pt);
    mt.ref.push_back(r.keypoints[j].pt);
    mt.query_index.push_back(int(i));
    mt.ref_index.push_back(int(j));
    mt.ratio.push_back(m.size() > 1 ? m[0].distance / std::max(m[1].distance, 1e-12f) : 0.f);
  }
  return mt;
}

Matches mutual_matches(const Features& q, const Features& r, const std::vector<std::vector<cv::DMatch>>& q2r,
                       const std::vector<std::vector<cv::DMatch>>& r2q) {
  Matches mt;
  mt.query_keypoints = int(q.keypoints.size());
  mt.ref_keypoints = int(r.keypoints.size());
  for (const auto& m : q2r) {
    if (m.empty()) continue;
    const size_t j = size_t(m[0].trainIdx);
    if (j >= r2q.size() || r2q[j].empty() || r2q[j][0].trainIdx != m[0].queryIdx) continue;
    mt.query.push_back(q.keypoints[size_t(m[0].queryIdx)].pt);
    mt.ref.push_back(r.keypoints[j].pt);
    mt.query_index.push_back(m[0].queryIdx);
    mt.ref_index.push_back(int(j));
    mt.ratio.push_back(m.size() > 1 ? m[0].distance / std::max(m[1].distance, 1e-12f) : 0.f);
  }
  return mt;
}

Matches ratio_test_matches(const Features& q, const Features& r, const std::vector<std::vector<cv::DMatch>>& knn,
                           double ratio) {
  Matches mt;
  mt.query_keypoints = int(q.keypoints.size());
  mt.ref_keypoints = int(r.keypoints.size());
  if (q.keypoints.size() < 2 || r.keypoints.size() < 2) return mt;
  for (const auto& m : knn)
    if (m.size() == 2 && m[0].distance < ratio * m[1].distance) {
      mt.query.push_back(q.keypoints[size_t(m[0].queryIdx)].pt);
      mt.ref.push_back(r.keypoints[size_t(m[0].trainIdx)].pt);
      mt.query_index.push_back(m[0].queryIdx);
      mt.ref_index.push_back(m[0].trainIdx);
      mt.ratio.push_back(m[0].distance / std::max(m[1].distance, 1e-12f));
    }
  return mt;
}

Matches match_features(const cv::Mat& query_bgr, const cv::Mat& ref_bgr, const MatchOptions& o) {
  return match_features(detect_query_features(query_bgr, o), detect_reference_features(ref_bgr, o), o);
}

HomographyResult estimate_homography(const cv::Mat& query_bgr, const cv::Mat& ref_bgr, const MatchOptions& o) {
  return estimate_homography(query_bgr, detect_reference_features(ref_bgr, o), o);
}

namespace {
HomographyResult homography_of_one_turn(const cv::Mat& query_bgr, const Features& ref_features, const MatchOptions& o);
}  // namespace

HomographyResult estimate_homography(const cv::Mat& query_bgr, const Features& ref_features, const MatchOptions& o) {
  const std::vector<double> turns = query_rotations(o);
  if (turns.size() == 1) {
    HomographyResult r = homography_of_one_turn(query_bgr, ref_features, o);
    r.query_rotation_deg = turns[0];
    return r;
  }
  // Each turn on its own: pooled, the copies' keypoints compete for every reference keypoint, the
  // wrong turns' far more numerous, and few right pairs stay mutual neighbours (ALIKED n16rot on
  // urban 20261226 years, 6 turns x 3 tilts pooled: 19 of 20 views at 6-10 inliers of ~500 matches).
  HomographyResult best;
  std::map<std::string, double> stage_sums;
  std::vector<std::string> stage_order;
  bool first = true;
  for (const double turn : turns) {
    MatchOptions one = o;
    one.query_rotations_deg = {turn};
    HomographyResult h = homography_of_one_turn(query_bgr, ref_features, one);
    h.query_rotation_deg = turn;
    for (const auto& [stage, s] : h.stage_seconds) {
      if (!stage_sums.count(stage)) stage_order.push_back(stage);
      stage_sums[stage] += s;
    }
    if (first || (h.ok && !best.ok) || (h.ok == best.ok && h.inliers > best.inliers)) best = std::move(h);
    first = false;
  }
  best.stage_seconds.clear();
  for (const std::string& stage : stage_order) best.stage_seconds.emplace_back(stage, stage_sums[stage]);
  return best;
}

namespace {
HomographyResult homography_of_one_turn(const cv::Mat& query_bgr, const Features& ref_features, const MatchOptions& o) {
  HomographyResult r;
  using Clock = std::chrono::steady_clock;
  const auto since = [](Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); };
  auto t = Clock::now();
  const Features fq = detect_query_features(query_bgr, o);
  r.stage_seconds.emplace_back("query_features_s", since(t));
  t = Clock::now();
  const Matches mt = match_features(fq, ref_features, o);
  r.stage_seconds.emplace_back("knn_s", since(t));
  cv::theRNG().state = 0x5eed5eedull;  // RANSAC's draws must not depend on what ran before on the thread
  r.query_keypoints = mt.query_keypoints;
  r.ref_keypoints = mt.ref_keypoints;
  if (mt.query_keypoints < 4 || mt.ref_keypoints < 4) {
    r.failure = "too few keypoints (" + std::to_string(mt.query_keypoints) + " in the query, " +
                std::to_string(mt.ref_keypoints) + " in the reference)";
    return r;
  }
  const std::vector<cv::Point2f>& pq = mt.query;
  const std::vector<cv::Point2f>& pr = mt.ref;
  r.matches = int(pq.size());
  if (pq.size() < size_t(std::max(4, o.min_inliers))) {
    const std::vector<bool> by_part = mutual_matching_by_part(o);
    const bool mixed = std::find(by_part.begin(), by_part.end(), !by_part[0]) != by_part.end();
    r.failure = std::string("too few matches ") +
                (mixed ? "(ratio test and mutual neighbours: " : by_part[0] ? "(mutual nearest neighbours: " : "after the ratio test (") +
                std::to_string(pq.size()) + ")";
    return r;
  }
  cv::Mat inl;
  t = Clock::now();
  const cv::Mat H = cv::findHomography(pq, pr, cv::USAC_MAGSAC, o.ransac_px, inl, 10000, 0.999);
  r.stage_seconds.emplace_back("ransac_s", since(t));
  r.inliers = inl.empty() ? 0 : cv::countNonZero(inl);
  if (H.empty() || r.inliers < o.min_inliers) {
    r.failure = "no homography with at least " + std::to_string(o.min_inliers) + " inliers (" +
                std::to_string(r.inliers) + " of " + std::to_string(r.matches) + " matches)";
    return r;
  }
  cv::Point2d centre(0, 0);
  for (int i = 0; i < inl.rows; ++i)
    if (inl.at<uint8_t>(i)) centre += cv::Point2d(pq[size_t(i)]);
  centre *= 1.0 / r.inliers;
  if (const std::string why = implausible_homography(cv::Matx33d(H), centre); !why.empty()) {
    r.failure = "the homography of " + std::to_string(r.inliers) + " inliers is no view of the ground: " + why;
    return r;
  }
  r.H = cv::Matx33d(H);
  r.ok = true;
  return r;
}
}  // namespace

std::string implausible_homography(const cv::Matx33d& H, const cv::Point2d& p) {
  const double w = H(2, 0) * p.x + H(2, 1) * p.y + H(2, 2);
  if (!(std::abs(w) > 0)) return "it sends its inliers to infinity";
  const double u = (H(0, 0) * p.x + H(0, 1) * p.y + H(0, 2)) / w, v = (H(1, 0) * p.x + H(1, 1) * p.y + H(1, 2)) / w;
  // The Jacobian of the map at p: how a small step in the query moves in the reference.
  const cv::Matx22d J((H(0, 0) - u * H(2, 0)) / w, (H(0, 1) - u * H(2, 1)) / w, (H(1, 0) - v * H(2, 0)) / w,
                      (H(1, 1) - v * H(2, 1)) / w);
  if (!(cv::determinant(J) > 0)) return "it mirrors the view";
  cv::Vec2d s;
  cv::SVD::compute(J, s, cv::SVD::NO_UV);
  char b[96];
  if (!(s[1] > 0) || s[0] / s[1] > 10) {
    const double ratio = s[1] > 0 ? s[0] / s[1] : INFINITY;
    if (ratio > 1000)
      std::snprintf(b, sizeof b, "it squeezes the view onto a line (over 1000:1; no camera foreshortens over 10:1)");
    else
      std::snprintf(b, sizeof b, "it squeezes the view %.0f:1 (no camera foreshortens over 10:1)", ratio);
    return b;
  }
  return "";
}

io::LatLonMap transfer_by_homography(const cv::Matx33d& H, int w, int h, const recon::GeoReference& ref) {
  io::LatLonMap m = io::LatLonMap::unknown(w, h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const cv::Vec3d x = H * cv::Vec3d(u, v, 1);
      if (!(x[2] > 0)) continue;
      if (ref.geodetic_at(x[0] / x[2], x[1] / x[2], m.lat(v, u), m.lon(v, u), m.alt(v, u))) m.valid(v, u) = 1;
    }
  return m;
}

io::LatLonMap transfer_centre(int w, int h, const recon::GeoReference& ref) {
  io::LatLonMap m = io::LatLonMap::unknown(w, h);
  const auto e = ref.ecef_at((ref.width() - 1) / 2.0, (ref.height() - 1) / 2.0);
  if (!e) return m;
  const geo::Geodetic g = ref.earth.to_geodetic(*e);
  for (size_t i = 0; i < m.lat.size(); ++i) {
    m.lat.data[i] = g.lat_deg;
    m.lon.data[i] = g.lon_deg;
    m.alt.data[i] = g.alt_m;
    m.valid.data[i] = 1;
  }
  return m;
}

}  // namespace skyreg::match
