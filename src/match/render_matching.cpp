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
}  // namespace

RenderMatcher::RenderMatcher(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o)
    : RenderMatcher(query_bgr, surface, o, detect_features(query_bgr, o)) {}

RenderMatcher::RenderMatcher(const cv::Mat& query_bgr, const ReferenceSurface& surface, const MatchOptions& o,
                             Features query_exact)
    : surface_(surface),
      options_(o),
      query_smoothed_(detect_features(smoothed(query_bgr), o)),
      query_exact_(std::move(query_exact)) {}

RenderMatcher::Pass RenderMatcher::render(const LocalCamera& camera, Mode mode) const {
  using Clock = std::chrono::steady_clock;
  Pass p;
  p.camera = camera;
  p.mode = mode;
  const auto t0 = Clock::now();
  const SurfaceView view = surface_.render(camera);
  const double raycast_s = seconds_since(t0);
  const auto t1 = Clock::now();
  cv::Mat inside;  // no keypoints on the rendering's own border with the void (nor where smoothing mixed it in)
  cv::erode(view.mask, inside, cv::Mat(), cv::Point(-1, -1), 4);
  p.rendered = detect_features(mode == Mode::smoothed ? smoothed(view.bgr) : view.bgr, options_, inside);
  const double features_s = seconds_since(t1);
  const auto t2 = Clock::now();
  const Features& q = query(p);
  if (p.rendered.keypoints.size() >= 2 && !q.keypoints.empty())
    p.knn = knn_match(q.descriptors, p.rendered.descriptors, 2, p.rendered.binary);
  const double matching_s = seconds_since(t2);
  const std::lock_guard<std::mutex> lock(profile_mutex_);
  ++profile_.passes;
  profile_.raycast_s += raycast_s;
  profile_.features_s += features_s;
  profile_.matching_s += matching_s;
  return p;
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
    if (m.size() < 2 || !(m[0].distance < ratio * m[1].distance)) continue;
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

int RenderMatcher::support(const LocalCamera& camera) const { return int(matches(render(camera), kSupportPx).size()); }

}  // namespace skyreg::match
