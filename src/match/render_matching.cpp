#include "skyreg/match/render_matching.hpp"
#include "skyreg/match/knn.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/timing.hpp"

namespace skyreg::match {

namespace {
cv::Mat smoothed(const cv::Mat& bgr) {
  cv::Mat out;
  cv::GaussianBlur(bgr, out, cv::Size(0, 0), RenderMatcher::kSmoothingPx);
  return out;
}
// Features detected on `small`, with their positions and sizes moved to the pixels of `full`.
Features detect_at_full_size(const cv::Mat& small, const cv::Mat& small_mask, cv::Size full, const MatchOptions& o) {
  Features f = detect_features(small, o, small_mask);
  const float sx = float(full.width) / float(small.cols), sy = float(full.height) / float(small.rows);
  for (cv::KeyPoint& k : f.keypoints) {
    k.pt.x = (k.pt.x + 0.5f) * sx - 0.5f;  // pixel centres to pixel centres
    k.pt.y = (k.pt.y + 0.5f) * sy - 0.5f;
    k.size *= sx;
  }
  return f;
}
// Keypoints of `bgr` (smoothed first for Mode::smoothed), detected on it at half size when `half`;
// positions and sizes are `bgr`'s pixels.
Features detect_for(const cv::Mat& bgr, RenderMatcher::Mode mode, bool half, const MatchOptions& o, const cv::Mat& mask) {
  const cv::Mat image = mode == RenderMatcher::Mode::smoothed ? smoothed(bgr) : bgr;
  if (!half) return detect_features(image, o, mask);
  cv::Mat small, small_mask;
  cv::resize(image, small, cv::Size((bgr.cols + 1) / 2, (bgr.rows + 1) / 2), 0, 0, cv::INTER_AREA);
  if (!mask.empty()) cv::resize(mask, small_mask, small.size(), 0, 0, cv::INTER_NEAREST);
  return detect_at_full_size(small, small_mask, bgr.size(), o);
}
// The same for a smoothed rendering ray-cast at half size (`small`, the image of a `full`-size
// camera): blurred as smoothing at full size and INTER_AREA's 2 x 2 blocks would have (their
// variances add: 0.8^2 and 0.5^2 full-size px^2), its border with the void eroded by half as much.
Features detect_on_half_rendering(const SurfaceView& small, cv::Size full, const MatchOptions& o) {
  cv::Mat image, inside;
  const double sigma = std::sqrt(RenderMatcher::kSmoothingPx * RenderMatcher::kSmoothingPx + 0.25) / 2;
  cv::GaussianBlur(small.bgr, image, cv::Size(0, 0), sigma);
  cv::erode(small.mask, inside, cv::Mat(), cv::Point(-1, -1), 2);
  return detect_at_full_size(image, inside, full, o);
}
// `c` at half size, as detect_for shrinks an image: (w + 1) / 2 x (h + 1) / 2, pixel centres to
// pixel centres.
LocalCamera half_size(const LocalCamera& c) {
  LocalCamera h = c;
  h.width = (c.width + 1) / 2;
  h.height = (c.height + 1) / 2;
  const double sx = double(c.width) / h.width, sy = double(c.height) / h.height;
  h.K(0, 0) = c.K(0, 0) / sx;
  h.K(0, 1) = c.K(0, 1) / sx;
  h.K(0, 2) = (c.K(0, 2) + 0.5) / sx - 0.5;
  h.K(1, 1) = c.K(1, 1) / sy;
  h.K(1, 2) = (c.K(1, 2) + 0.5) / sy - 0.5;
  return h;
}
}  // namespace

RenderMatcher::RenderMatcher(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o)
    : surface_(surface),
      options_(o),
      mutual_by_part_(mutual_matching_by_part(o)),
      mutual_(uses_mutual_matching(o)),
      query_bgr_(query_bgr.clone()) {}

RenderMatcher::RenderMatcher(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o,
                             Features query_exact)
    : surface_(surface),
      options_(o),
      mutual_by_part_(mutual_matching_by_part(o)),
      mutual_(uses_mutual_matching(o)),
      query_bgr_(query_bgr.clone()) {
  query_features_[1][0] = std::move(query_exact);
  std::call_once(made_[1][0], [] {});  // given
}

// Every Pass comes from render(), which made the query's features of its mode and size first.
const Features& RenderMatcher::query(const Pass& p) const { return query_features_[p.mode == Mode::exact][p.half]; }

bool RenderMatcher::detects_at_half(const LocalCamera& camera) const {
  const double r = surface_.reference_px_per_pixel(camera);
  return r > 0 && r <= kHalfBelow;
}

RenderMatcher::Pass RenderMatcher::render(const LocalCamera& camera, Mode mode, bool full_size, bool screening) const {
  using Clock = std::chrono::steady_clock;
  Pass p;
  p.camera = camera;
  p.mode = mode;
  const auto t0 = Clock::now();
  // (The exact matches stay at full size: at half, the polish's cameras came out 0.17 -> 0.35 m GE
  // on urban 42 ideal.)
  p.half = mode == Mode::smoothed && !full_size && detects_at_half(camera);
  p.rendered_half = p.half && screening;
  const SurfaceView view = view_from(p.rendered_half ? half_size(camera) : camera);
  const double raycast_s = seconds_since(t0);
  const auto t1 = Clock::now();
  const int m = mode == Mode::exact, h = p.half;
  std::call_once(made_[m][h], [&] { query_features_[m][h] = detect_for(query_bgr_, mode, p.half, options_, cv::Mat()); });
  if (p.rendered_half) {
    p.rendered = detect_on_half_rendering(view, cv::Size(camera.width, camera.height), options_);
  } else {
    cv::Mat inside;  // no keypoints on the rendering's own border with the void (nor where smoothing mixed it in)
    cv::erode(view.mask, inside, cv::Mat(), cv::Point(-1, -1), 4);
    p.rendered = detect_for(view.bgr, mode, p.half, options_, inside);
  }
  const double features_s = seconds_since(t1);
  const auto t2 = Clock::now();
  const Features& q = query(p);
  if (p.rendered.keypoints.size() >= 2 && !q.keypoints.empty()) {
    if (mutual_) {
      KnnBothWays both = knn_match_both_ways(q, p.rendered, 2, 1);
      p.knn = std::move(both.query_to_train);
      p.rendered_nearest.assign(p.rendered.keypoints.size(), -1);
      for (size_t j = 0; j < both.train_to_query.size(); ++j)
        if (!both.train_to_query[j].empty()) p.rendered_nearest[j] = both.train_to_query[j][0].trainIdx;
    } else {
      p.knn = knn_match(q, p.rendered, 2);
    }
  }
  const double matching_s = seconds_since(t2);
  const std::lock_guard<std::mutex> lock(profile_mutex_);
  ++profile_.passes;
  profile_.raycast_s += raycast_s;
  profile_.features_s += features_s;
  profile_.matching_s += matching_s;
  return p;
}

SurfaceView RenderMatcher::view_from(const LocalCamera& c) const {
  const auto same = [&c](const LocalCamera& o) {
    return o.K == c.K && o.cam_to_local == c.cam_to_local && o.centre == c.centre && o.width == c.width &&
           o.height == c.height;
  };
  {
    const std::lock_guard<std::mutex> lock(views_mutex_);
    for (const auto& [camera, view] : recent_views_)
      if (same(camera)) return view;  // (cv::Mat shares the pixels; no caller writes to them)
  }
  SurfaceView view = surface_.render(c);
  const std::lock_guard<std::mutex> lock(views_mutex_);
  recent_views_.emplace_back(c, view);
  if (recent_views_.size() > kRecentViews) recent_views_.erase(recent_views_.begin());
  return view;
}

RenderMatcher::Profile RenderMatcher::profile() const {
  const std::lock_guard<std::mutex> lock(profile_mutex_);
  return profile_;
}

std::vector<std::pair<int, int>> RenderMatcher::matches(const Pass& p, double radius_px, cv::Point2d shift) const {
  // One query keypoint per rendered one (the nearest in descriptor space): keypoints detected at
  // several scales on one spot would otherwise all count.
  std::vector<int> best(p.rendered.keypoints.size(), -1);
  std::vector<float> best_distance(p.rendered.keypoints.size(), 0);
  const double ratio = p.mode == Mode::smoothed ? kRatio : options_.ratio;
  for (const auto& m : p.knn) {
    if (!m.empty() && mutual_for(mutual_by_part_, query(p), m[0].queryIdx)) {
      if (p.rendered_nearest[size_t(m[0].trainIdx)] != m[0].queryIdx) continue;
    } else if (m.size() < 2 || !(m[0].distance < ratio * m[1].distance)) {
      continue;
    }
    const cv::Point2f &q = query(p).keypoints[size_t(m[0].queryIdx)].pt, &v = p.rendered.keypoints[size_t(m[0].trainIdx)].pt;
    if (std::hypot(v.x - q.x - shift.x, v.y - q.y - shift.y) > radius_px) continue;
    const size_t j = size_t(m[0].trainIdx);
    if (best[j] < 0 || m[0].distance < best_distance[j]) {
      best[j] = m[0].queryIdx;
      best_distance[j] = m[0].distance;
    }
  }
  std::vector<std::pair<int, int>> out;
  for (size_t j = 0; j < best.size(); ++j)
    if (best[j] >= 0) out.emplace_back(best[j], int(j));
  return out;
}

double RenderMatcher::chance(const Pass& p, double radius_px) const {
  const double off = std::max(48.0, 2 * radius_px + 16);  // the shifted windows must miss the true ones
  double n = 0;
  for (const cv::Point2d d : {cv::Point2d(off, 0), cv::Point2d(-off, 0), cv::Point2d(0, off), cv::Point2d(0, -off)})
    n += double(matches(p, radius_px, d).size());
  return n / 4;
}

void RenderMatcher::correspondences(const Pass& p, double radius_px, std::vector<Eigen::Vector3d>& points,
                                    std::vector<cv::Point2f>& pixels) const {
  points.clear();
  pixels.clear();
  for (const auto& [i, j] : matches(p, radius_px)) {
    const cv::Point2f& r = p.rendered.keypoints[size_t(j)].pt;
    if (const auto X = surface_.point_at(p.camera, r.x, r.y)) {
      points.push_back(*X);
      pixels.push_back(query(p).keypoints[size_t(i)].pt);
    }
  }
}

int RenderMatcher::support(const LocalCamera& camera, bool full_size) const {
  return int(matches(render(camera, Mode::smoothed, full_size), kSupportPx).size());
}

}  // namespace skyreg::match
