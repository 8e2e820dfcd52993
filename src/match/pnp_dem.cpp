#include "skyreg/match/pnp_dem.hpp"
#include "skyreg/match/knn.hpp"
#include "skyreg/match/p3p.hpp"

#include <Eigen/LU>
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <random>
#include <tuple>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/camera/rotation.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"
#include "skyreg/core/timing.hpp"
#include "skyreg/geo/distance.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/match/prepared_reference.hpp"
#include "skyreg/match/reference_surface.hpp"
#include "skyreg/match/render_matching.hpp"
#include "skyreg/raycast/scene.hpp"

namespace skyreg::match {

namespace {

cv::Matx33d intrinsics(double f, int w, int h) { return {f, 0, w / 2.0, 0, f, h / 2.0, 0, 0, 1}; }

// The focals PnP is tried at: 24 log-spaced, 0.3 to 3 image widths.
std::vector<double> focal_grid(int w) {
  std::vector<double> grid;
  for (int k = 0; k < 24; ++k) grid.push_back(w * 0.3 * std::pow(10.0, k / 23.0));
  return grid;
}
// With a focal prior (--focal): 24 log-spaced within its tolerance instead.
std::vector<double> focal_grid(int w, const MatchOptions& o) {
  if (!(o.focal_prior_px > 0)) return focal_grid(w);
  std::vector<double> grid;
  const double lo = o.focal_prior_px / (1 + o.focal_prior_tolerance), hi = o.focal_prior_px * (1 + o.focal_prior_tolerance);
  for (int k = 0; k < 24; ++k) grid.push_back(lo * std::pow(hi / lo, k / 23.0));
  return grid;
}

// Whether focal f lies inside the range `grid` searches, clear of its ends: a refined focal that ran
// to an end, or past it (refine() keeps 0.25 to 4 widths), is the focal-distance ambiguity running
// away, not the query's camera.
bool inside_search_range(const std::vector<double>& grid, double f) {
  return f > grid.front() * 1.01 && f < grid.back() * 0.99;
}

// 3D reference points (local ENU) with their query pixels, and which keypoints they came from.
struct Correspondences {
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  size_t size() const { return obj.size(); }
  void add(const Eigen::Vector3d& X, const cv::Point2f& x) {
    obj.emplace_back(X.x(), X.y(), X.z());
    img.emplace_back(x.x, x.y);
  }
};

struct CameraGuess {
  double f = 0;
  cv::Mat rvec, tvec;
  std::vector<int> inliers;  // indices into the correspondences it was fitted to
  double rms_px = 0;
  bool valid() const { return !rvec.empty(); }
};

// A camera's projection with its rotation matrix made once: the loops below project hundreds to
// thousands of points per camera, and the third round ~10^5 cameras (Rodrigues per point was most
// of their cost).
struct Projection {
  cv::Matx33d R;  // world to camera
  cv::Vec3d t;
  double f, cx, cy;
  Projection(const cv::Matx33d& R, const cv::Vec3d& t, double f, int W, int H)
      : R(R), t(t), f(f), cx(W / 2.0), cy(H / 2.0) {}
  Projection(const CameraGuess& g, int W, int H) : t(g.tvec), f(g.f), cx(W / 2.0), cy(H / 2.0) {
    cv::Rodrigues(g.rvec, R);
  }
  explicit Projection(const LocalCamera& c) : f(c.K(0, 0)), cx(c.K(0, 2)), cy(c.K(1, 2)) {
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) R(a, b) = c.cam_to_local(b, a);
    const Eigen::Vector3d tc = -c.cam_to_local.transpose() * c.centre;
    t = cv::Vec3d(tc.x(), tc.y(), tc.z());
  }
  cv::Vec3d to_camera(const cv::Point3d& X) const { return R * cv::Vec3d(X.x, X.y, X.z) + t; }
  // The pixel of a point in front of the camera (z > 0); nullopt behind it.
  std::optional<cv::Point2d> pixel(const cv::Point3d& X) const {
    const cv::Vec3d Xc = to_camera(X);
    if (!(Xc[2] > 0)) return std::nullopt;
    return cv::Point2d(f * Xc[0] / Xc[2] + cx, f * Xc[1] / Xc[2] + cy);
  }
};

// A P3P pose at focal f as a camera guess (no inliers yet).
CameraGuess camera_guess(double f, const P3PPose& p) {
  CameraGuess g;
  g.f = f;
  cv::Rodrigues(cv::Mat(p.R), g.rvec);
  g.tvec = cv::Mat(p.t, true);
  return g;
}

// The camera centre in the local frame.
Eigen::Vector3d centre_of(const CameraGuess& g) {
  cv::Mat R;
  cv::Rodrigues(g.rvec, R);
  const cv::Mat c = -R.t() * g.tvec;
  return {c.at<double>(0), c.at<double>(1), c.at<double>(2)};
}

// Whether a camera can physically be where it was fitted. Reprojection alone cannot tell a camera
// above the surface from its mirror image below it (seen from underneath, the same points project
// the same way up to the choice of focal): on urban views with repeated facades, RANSAC sometimes
// prefers such a camera. A drone is above the surface under it; off a tile's grid, or for a
// perspective reference, it is at least above the lowest known surface point.
using Admissible = std::function<bool(const CameraGuess&)>;

// Calls visit(i, squared error) for every correspondence i that `p` projects within `px` of its
// query pixel, in front of the camera.
template <class Visit>
void for_each_inlier(const Projection& p, const Correspondences& c, double px, Visit&& visit) {
  const double px2 = px * px;
  for (size_t i = 0; i < c.size(); ++i) {
    const std::optional<cv::Point2d> x = p.pixel(c.obj[i]);
    if (!x) continue;
    const double du = x->x - c.img[i].x, dv = x->y - c.img[i].y, e2 = du * du + dv * dv;
    if (e2 <= px2) visit(i, e2);
  }
}

// Correspondences that `g` projects within `px` of their query pixel, in front of the camera.
// Their RMS reprojection error goes to *rms_px.
std::vector<int> inliers_of(const CameraGuess& g, const Correspondences& c, int W, int H, double px,
                            double* rms_px = nullptr) {
  std::vector<int> in;
  double sum2 = 0;
  for_each_inlier(Projection(g, W, H), c, px, [&](size_t i, double e2) {
    in.push_back(int(i));
    sum2 += e2;
  });
  if (rms_px) *rms_px = in.empty() ? 0 : std::sqrt(sum2 / double(in.size()));
  return in;
}

// How many correspondences `p` projects within `px` of their query pixel, in front of the camera,
// if that is more than `to_beat`; otherwise some count no higher than `to_beat` (it stops once the
// points left cannot lift it above).
int inliers_above(const Projection& p, const Correspondences& c, double px, int to_beat) {
  const double px2 = px * px;
  const int n = int(c.size());
  int in = 0;
  for (int i = 0; i < n; ++i) {
    if (in + (n - i) <= to_beat) return in;
    const std::optional<cv::Point2d> x = p.pixel(c.obj[size_t(i)]);
    if (!x) continue;
    const double du = x->x - c.img[size_t(i)].x, dv = x->y - c.img[size_t(i)].y;
    in += du * du + dv * dv <= px2;
  }
  return in;
}

// The draws RANSAC still needs for `confidence` that one of them was clean, with `inliers` of `n`
// correspondences right and samples of `sample` (OpenCV's RANSACUpdateNumIters).
int draws_needed(double confidence, int inliers, int n, int sample, int cap) {
  const double clean = std::pow(double(inliers) / n, sample);
  if (!(clean > 0)) return cap;
  if (clean >= 1) return 1;
  const double need = std::log(1 - confidence) / std::log(1 - clean);
  return need >= cap ? cap : std::max(1, int(std::ceil(need)));
}

// RANSAC PnP at one focal: P3P (P3PSolver) on random triples, every solution scored on all
// correspondences, the draws cut by confidence 0.9999; the best camera is then refined
// (Levenberg-Marquardt) on its inliers when that explains at least as many. This replaced OpenCV's
// solvePnPRansac (AP3P) for its cost: it scores through projectPoints (41 us per 1000 points, 2/3 of
// its 60 us per draw) and its AP3P plumbing takes 17 us, against 2 us for the solve and a few for the
// scoring here. Its samples were 4 points (the 4th picks among P3P's solutions), clean w^4 of the
// time at an inlier ratio w; a triple with every solution scored is clean w^3 of the time.
bool ransac_at_focal(const Correspondences& c, double f, int W, int H, double px, int iterations, uint64_t seed,
                     CameraGuess& out) {
  const int n = int(c.size());
  const P3PSolver solver(c.obj, c.img, f, W / 2.0, H / 2.0);
  cv::RNG rng(seed);
  int best = 3, draws = iterations;  // a camera must explain a point beyond its sample
  std::optional<P3PPose> best_pose;
  std::array<P3PPose, 4> poses;
  for (int d = 0; d < draws; ++d) {
    const size_t a = size_t(rng.uniform(0, n)), b = size_t(rng.uniform(0, n)), e = size_t(rng.uniform(0, n));
    const int solutions = solver.solve(a, b, e, poses);  // none unless distinct (and not degenerate)
    for (int s = 0; s < solutions; ++s) {
      const P3PPose& pose = poses[size_t(s)];
      const int in = inliers_above(Projection(pose.R, pose.t, f, W, H), c, px, best);
      if (in <= best) continue;
      best = in;
      best_pose = pose;
      draws = std::min(draws, draws_needed(0.9999, best, n, 3, iterations));
    }
  }
  if (!best_pose) return false;
  out = camera_guess(f, *best_pose);
  out.inliers = inliers_of(out, c, W, H, px);
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (const int i : out.inliers) obj.push_back(c.obj[size_t(i)]), img.push_back(c.img[size_t(i)]);
  CameraGuess refined = out;
  refined.rvec = out.rvec.clone();
  refined.tvec = out.tvec.clone();
  try {
    cv::solvePnPRefineLM(obj, img, intrinsics(f, W, H), cv::noArray(), refined.rvec, refined.tvec);
    refined.inliers = inliers_of(refined, c, W, H, px);
    if (refined.inliers.size() >= out.inliers.size()) out = refined;
  } catch (const cv::Exception&) {
    // degenerate inliers: the sample's camera stands
  }
  return true;
}

// RANSAC PnP (ransac_at_focal) at each focal of `focals`, in parallel: every admissible camera that
// sees its inliers in front, most inliers first. Each focal draws from its own seeded generator, so
// that nothing depends on which thread ran what before.
std::vector<CameraGuess> ransac_pnp(const Correspondences& c, const std::vector<double>& focals, int W, int H,
                                    double px, const Admissible& admissible, int iterations = 3000) {
  std::vector<CameraGuess> all;
  if (c.size() < 4) return all;
  std::vector<std::optional<CameraGuess>> per_focal(focals.size());
  parallel_for_each_index(focals.size(), default_thread_count(), [&](size_t k) {
    CameraGuess g;
    if (!ransac_at_focal(c, focals[k], W, H, px, iterations, 0x5eed5eedull + k, g) || !admissible(g)) return;
    g.inliers = inliers_of(g, c, W, H, px, &g.rms_px);
    per_focal[k] = g;
  });
  for (auto& g : per_focal)
    if (g) all.push_back(std::move(*g));
  std::stable_sort(all.begin(), all.end(),
                   [](const CameraGuess& a, const CameraGuess& b) { return a.inliers.size() > b.inliers.size(); });
  return all;
}

// Joint focal + pose refinement on the inliers (principal point fixed at the centre, no distortion).
// Least squares can run away on a weak inlier set (a focal of a few pixels): the refined camera is
// kept only when its focal stays in the search range and it explains at least as many points.
CameraGuess refine(const CameraGuess& g, const Correspondences& c, int W, int H, double px) {
  std::vector<cv::Point3f> oi;
  std::vector<cv::Point2f> ii;
  for (const int i : g.inliers) {
    oi.emplace_back(float(c.obj[size_t(i)].x), float(c.obj[size_t(i)].y), float(c.obj[size_t(i)].z));
    ii.emplace_back(float(c.img[size_t(i)].x), float(c.img[size_t(i)].y));
  }
  cv::Mat K(intrinsics(g.f, W, H)), dist = cv::Mat::zeros(5, 1, CV_64F);
  std::vector<cv::Mat> rv{g.rvec.clone()}, tv{g.tvec.clone()};
  const int flags = cv::CALIB_USE_INTRINSIC_GUESS | cv::CALIB_FIX_PRINCIPAL_POINT | cv::CALIB_FIX_ASPECT_RATIO |
                    cv::CALIB_ZERO_TANGENT_DIST | cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_FIX_K3 |
                    cv::CALIB_USE_EXTRINSIC_GUESS;
  CameraGuess out = g;
  try {
    out.rms_px = cv::calibrateCamera(std::vector<std::vector<cv::Point3f>>{oi}, std::vector<std::vector<cv::Point2f>>{ii},
                                     cv::Size(W, H), K, dist, rv, tv, flags);
  } catch (const cv::Exception&) {
    return g;
  }
  out.f = K.at<double>(0, 0);
  out.rvec = rv[0];
  out.tvec = tv[0];
  if (!std::isfinite(out.rms_px) || !(out.f >= 0.25 * W && out.f <= 4.0 * W)) return g;
  out.inliers = inliers_of(out, c, W, H, px, &out.rms_px);
  return out.inliers.size() >= g.inliers.size() ? out : g;
}

// The share of the query image inside the convex hull of the inliers' query pixels.
double hull_fraction(const std::vector<int>& inliers, const Correspondences& c, int W, int H) {
  std::vector<cv::Point2f> pts, hull;
  for (const int i : inliers) pts.emplace_back(float(c.img[size_t(i)].x), float(c.img[size_t(i)].y));
  if (pts.size() < 3) return 0;
  cv::convexHull(pts, hull);
  return cv::contourArea(hull) / (double(W) * H);
}

// Whether (dx, dy) is farther than r from the origin, decided as std::hypot(dx, dy) > r decides it
// (the benchmarks were measured with that) at a fraction of its cost, which was a fifth of a failing
// view's time: by the squares, and by hypot only within 1e-9 of the boundary, where their rounding
// could disagree.
bool farther_than(double dx, double dy, double r) {
  const double d2 = dx * dx + dy * dy, r2 = r * r;
  if (d2 > r2 * (1 + 1e-9)) return true;
  if (d2 < r2 * (1 - 1e-9)) return false;
  return std::hypot(dx, dy) > r;
}

// Guided matching (Hartley & Zisserman, Sec. 4.7.2): every lifted reference keypoint is projected
// into the query with the current camera and matched to the nearest (in descriptor space) of its
// `top_k` global nearest neighbours that lies within `radius_px` of that projection. Across the
// modality gap the right partner is often in the top few without passing a ratio test; requiring
// the top-k rank keeps chance pairs rare (k * pi r^2 / image area per keypoint), so a wrong camera
// cannot confirm itself with random neighbours in its windows.
Correspondences guided_matches(const Projection& projection, const Features& fq,
                               const std::vector<std::vector<cv::DMatch>>& ref_to_query_knn,
                               const std::vector<std::optional<Eigen::Vector3d>>& lifted, double radius_px) {
  std::vector<int> best_ref(fq.keypoints.size(), -1);
  std::vector<float> best_dist(fq.keypoints.size(), 1e30f);
  for (size_t j = 0; j < ref_to_query_knn.size(); ++j) {
    if (!lifted[j]) continue;
    const std::optional<cv::Point2d> x = projection.pixel({lifted[j]->x(), lifted[j]->y(), lifted[j]->z()});
    if (!x) continue;
    const double u = x->x, v = x->y;
    for (const cv::DMatch& m : ref_to_query_knn[j]) {  // sorted by distance: the first in the window wins
      const cv::Point2f& p = fq.keypoints[size_t(m.trainIdx)].pt;
      if (farther_than(p.x - u, p.y - v, radius_px)) continue;
      if (m.distance < best_dist[size_t(m.trainIdx)]) {  // one reference keypoint per query keypoint
        best_dist[size_t(m.trainIdx)] = m.distance;
        best_ref[size_t(m.trainIdx)] = int(j);
      }
      break;
    }
  }
  Correspondences c;
  for (size_t i = 0; i < best_ref.size(); ++i)
    if (best_ref[i] >= 0) c.add(*lifted[size_t(best_ref[i])], fq.keypoints[i].pt);
  return c;
}

// The sizes guided_matches would return at each of `shifts` of the windows, from one projection of
// every lifted keypoint. The third round ranks 10^4-10^5 cameras by guided matches over chance (five
// matchings each: no shift and the four of guided_and_decoy's chance level) and needs only the counts: the query
// keypoints taken are marked in a per-thread array, stamped afresh for each call, instead of filling
// two arrays the size of the query's keypoints and collecting the matches every time.
template <size_t N>
std::array<int, N> guided_match_counts(const Projection& projection, const Features& fq,
                                       const std::vector<std::vector<cv::DMatch>>& ref_to_query_knn,
                                       const std::vector<std::optional<Eigen::Vector3d>>& lifted, double radius_px,
                                       const std::array<cv::Point2d, N>& shifts) {
  thread_local std::vector<uint32_t> taken;  // [shift * keypoints + keypoint]: the stamp of the call that took it
  thread_local uint32_t stamp = 0;
  const size_t nq = fq.keypoints.size();
  if (taken.size() < N * nq) taken.assign(N * nq, 0), stamp = 0;
  if (++stamp == 0) std::fill(taken.begin(), taken.end(), 0), stamp = 1;  // wrapped round
  std::array<int, N> counts{};
  for (size_t j = 0; j < ref_to_query_knn.size(); ++j) {
    if (!lifted[j]) continue;
    const std::optional<cv::Point2d> x = projection.pixel({lifted[j]->x(), lifted[j]->y(), lifted[j]->z()});
    if (!x) continue;
    for (size_t s = 0; s < N; ++s) {
      const double u = x->x + shifts[s].x, v = x->y + shifts[s].y;
      for (const cv::DMatch& m : ref_to_query_knn[j]) {  // the first in the window, as guided_matches
        const cv::Point2f& p = fq.keypoints[size_t(m.trainIdx)].pt;
        if (farther_than(p.x - u, p.y - v, radius_px)) continue;
        uint32_t& t = taken[s * nq + size_t(m.trainIdx)];
        if (t != stamp) t = stamp, ++counts[s];
        break;
      }
    }
  }
  return counts;
}

// The matches against a rendering within `radius_px`, as PnP correspondences (rendered 3D point,
// query pixel).
Correspondences rendered_correspondences(const RenderMatcher& m, const RenderMatcher::Pass& p, double radius_px) {
  std::vector<Eigen::Vector3d> points;
  std::vector<cv::Point2f> pixels;
  m.correspondences(p, radius_px, points, pixels);
  Correspondences c;
  for (size_t i = 0; i < points.size(); ++i) c.add(points[i], pixels[i]);
  return c;
}

// The camera `g` in the local frame, for ReferenceSurface.
LocalCamera local_camera(const CameraGuess& g, int W, int H) {
  cv::Mat R;
  cv::Rodrigues(g.rvec, R);
  LocalCamera c;
  c.K << g.f, 0, W / 2.0, 0, g.f, H / 2.0, 0, 0, 1;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) c.cam_to_local(a, b) = R.at<double>(b, a);
  c.centre = centre_of(g);
  c.width = W;
  c.height = H;
  return c;
}

// The camera `g` of the local frame `frame` as an ECEF pinhole camera.
camera::PinholeCamera to_pinhole(const CameraGuess& g, const geo::EnuFrame& frame, int W, int H) {
  const LocalCamera local = local_camera(g, W, H);
  camera::PinholeCamera cam;
  cam.width = W;
  cam.height = H;
  cam.K = local.K;
  cam.cam2world.setIdentity();
  cam.cam2world.topLeftCorner<3, 3>() = frame.enu_to_ecef_rotation() * local.cam_to_local;
  cam.cam2world.topRightCorner<3, 1>() = frame.enu_to_ecef(local.centre);
  return cam;
}
}  // namespace

namespace {
// Inliers bunched in a corner of the query cannot fix the focal: a longer focal further away
// projects a small patch the same way. Such a camera (under 2% of the image; right ones on the
// urban seeds cover 10% and more) is refused rather than trusted.
constexpr double kMinHullFraction = 0.02;
// Chance level of a matching around a camera: the candidates that windows shifted well off its
// projections collect (repeated facades and roof textures find partners anywhere). A camera is
// trusted only when it explains several times as many matches as chance brings; wrong cameras on
// these views sit near 1x, right ones from 4x up (urban seeds 7, 42 and 2027).
constexpr double kOverChance = 3.0;
constexpr int kMinSeedInliers = 6;  // a seed camera for guided matching, not yet an answer

// The third round's hypotheses: drone cameras hold the horizon level (a gimbal) and look down, so a
// P3P solution rolled more than kMaxRollDeg about its optical axis (upside down included), or that
// looks up, is no drone's camera. On the failed urban views this removes most of the solutions.
constexpr double kMaxRollDeg = 15;
constexpr int kUprightDraws = 8000;      // per focal and per pool of matches
constexpr size_t kScreened = 40;         // distinct hypotheses screened by rendering, by global inliers
constexpr size_t kScreenedByGuided = 20;  // and then by guided matches over chance
constexpr size_t kScreenedLocal = 20;     // and then from local triples, by guided matches over chance
constexpr size_t kScreenedLow = 20;       // and then from more local triples, with 4-5 inliers
constexpr size_t kScreenedConsistent = 20;  // and last from local triples of the most consistent knn pairs
constexpr size_t kConsistentPool = 500;     // knn pairs kept, those most neighbours agree with first
constexpr double kConsistentRadius = 30;    // m: the neighbours that vote for a pair (3D, horizontally)
constexpr int kConsistentDraws = 2000;      // local triples of those pairs per focal
constexpr int kLowDraws = 2 * kUprightDraws;
constexpr int kMinLowInliers = 4;
constexpr double kLocalRadius = 150;      // m: a local triple's matches lie this close to its first (3D, horizontally)
constexpr int kScreenInliers = 10;       // PnP inliers on a screening rendering to become a seed
constexpr int kScreenedAtOnce = 2;       // third-round hypotheses screened side by side (threads)
constexpr int kPolishPasses = 2;         // fits of the camera found to its exact rendered matches (polish)
// One registration's search for the query camera: the matches and what is derived from them, the
// candidate cameras' tests, and the best camera found so far.
class CameraSearch {
 public:
  // `prepared`: the reference's features come from it (made there on first use); nullptr: detected here.
  // `truth`: the true camera, checked after the search (check_true_camera); nullptr: none.
  CameraSearch(const cv::Mat& query, const ReferenceSurface& surface, const PreparedReference* prepared,
               const MatchOptions& o, const camera::PinholeCamera* truth = nullptr);
  PnpResult run();

 private:
  // A camera that passed the tests on the matches it was fitted to (enough inliers, above the
  // surface, inliers spread, 3x more than chance), with what they measured.
  struct Candidate {
    CameraGuess camera;  // its inliers index the matches it was fitted to (only their count is used)
    double hull = 0, chance = 0;
    int guided = 0, rendered = 0;  // how many matches it was fitted to, by source (0, 0: the global ones)
  };

  bool admissible(const CameraGuess& g) const;
  // Guided matches (8 px window) around `p`, and their chance level: the mean count in windows
  // shifted 48 px in four directions.
  std::pair<int, double> guided_and_decoy(const Projection& p) const;
  Correspondences consistent_pairs() const;
  bool passes(const CameraGuess& g, const Correspondences& from, bool explain_half,
              const std::function<double()>& chance, Candidate& out);
  void offer(const Candidate& c, int support);
  CameraGuess refit(const CameraGuess& g, const Correspondences& c) const;
  void try_seed(const CameraGuess& s, const Correspondences* fitted_to = nullptr);
  void search_seeds(const Correspondences& distinctive);
  // The third round's hypotheses, list by list: each list, in its order and each hypothesis in a
  // cluster of its own among all before, goes to `screen`, and the next list is made only when
  // `screen` returns false. `seconds`: the time spent making them.
  void upright_hypotheses(const Correspondences& distinctive,
                          const std::function<bool(const std::vector<CameraGuess>&)>& screen, double& seconds);
  void screen_upright_hypotheses(const Correspondences& distinctive);
  void polish();
  PnpResult search();
  PnpResult finish();
  TrueCameraCheck check_true_camera(const PnpResult& found);
  void match_knn();

  const cv::Mat& query_;
  const recon::GeoReference& ref_;
  const MatchOptions& o_;
  const camera::PinholeCamera* truth_;
  const int W_, H_;
  const geo::EnuFrame frame_;
  Features fq_, fr_;
  std::vector<std::optional<Eigen::Vector3d>> lifted_;  // per reference keypoint: its 3D point
  Correspondences global_;                              // the ratio-test matches with a 3D point
  std::vector<float> global_ratio_;
  std::vector<std::vector<cv::DMatch>> knn_;            // reference keypoint -> 5 nearest query ones
  double lowest_alt_ = std::numeric_limits<double>::infinity();
  Admissible admissible_;
  const ReferenceSurface& surface_;
  std::optional<RenderMatcher> rendered_;  // the query against renderings
  PnpResult r_;
  CameraGuess cam_;  // the best trusted camera so far
  int cam_support_ = 0, best_seen_ = 0, seed_inliers_ = 0, rejected_ = 0;
  // Cameras with enough inliers refused before the chance tests: below the surface, or fitting under
  // half of the matches grown around them (for the failure message).
  int refused_below_surface_ = 0, refused_under_half_ = 0;
  int round_ = 0;  // the search round running
  std::vector<CameraGuess> tried_;
  // MatchOptions::budget_s: when the search must stop, and whether it did.
  std::chrono::steady_clock::time_point deadline_ = std::chrono::steady_clock::time_point::max();
  bool out_of_time();
  // ransac_pnp with this search's image size, threshold and admissibility, timed for the profile.
  std::vector<CameraGuess> fit_pnp(const Correspondences& c, const std::vector<double>& focals, int iterations = 3000) const;
  mutable double ransac_s_ = 0;
};

CameraSearch::CameraSearch(const cv::Mat& query, const ReferenceSurface& surface, const PreparedReference* prepared,
                           const MatchOptions& o, const camera::PinholeCamera* truth)
    : query_(query), ref_(surface.reference()), o_(o), truth_(truth), W_(query.cols), H_(query.rows),
      frame_(surface.frame()), surface_(surface) {
  if (truth && (truth->width != query.cols || truth->height != query.rows))
    fail("the true camera is " + std::to_string(truth->width) + "x" + std::to_string(truth->height) +
         ", the query " + std::to_string(query.cols) + "x" + std::to_string(query.rows));
  const auto t0 = std::chrono::steady_clock::now();
  // OpenCV's thread-local RNG gets a fixed state per registration, so no step that draws from it can
  // depend on what ran before on the thread (bench's order).
  cv::theRNG().state = 0x5eed5eedull;
  Features untilted;  // the renderings' exact matching needs these too: detected once
  fq_ = detect_query_features(query, o, &untilted);
  if (has_untilted_copy(o))
    rendered_.emplace(query, surface_, o, std::move(untilted));
  else
    rendered_.emplace(query, surface_, o);
  fr_ = prepared ? prepared->features(o) : detect_reference_features(ref_.bgr, o);  // a copy shares the descriptors
  lifted_.resize(fr_.keypoints.size());
  for (size_t j = 0; j < fr_.keypoints.size(); ++j)
    if (const auto e = ref_.ecef_at(fr_.keypoints[j].pt.x, fr_.keypoints[j].pt.y)) lifted_[j] = frame_.ecef_to_enu(*e);
  Matches own;
  if (!o.given_matches && fq_.keypoints.size() >= 2 && fr_.keypoints.size() >= 2) {
    // The ratio test's neighbours and guided matching's (match_knn) from one set of products.
    KnnBothWays both = knn_match_both_ways(fq_, fr_, 2, 5);
    own = matches_by_rule(fq_, fr_, both, o);
    if (fq_.keypoints.size() >= 5) knn_ = std::move(both.train_to_query);
  } else if (!o.given_matches) {
    own = match_features(fq_, fr_, o);
  }
  const Matches& mt = o.given_matches ? *o.given_matches : own;
  r_.query_keypoints = mt.query_keypoints;
  r_.ref_keypoints = mt.ref_keypoints;
  r_.matches = int(mt.query.size());
  for (size_t i = 0; i < mt.query.size(); ++i) {
    // The detector's matches are lifted at their keypoint; given ones where they land on the reference.
    std::optional<Eigen::Vector3d> x;
    if (!o.given_matches) x = lifted_[size_t(mt.ref_index[i])];
    else if (const auto e = ref_.ecef_at(mt.ref[i].x, mt.ref[i].y)) x = frame_.ecef_to_enu(*e);
    if (!x) continue;
    global_.add(*x, mt.query[i]);
    global_ratio_.push_back(i < mt.ratio.size() ? mt.ratio[i] : 0.f);
  }
  r_.lifted = int(global_.size());
  for (size_t i = 0; i < ref_.geodetic.alt.size(); ++i)
    if (ref_.valid.data[i]) lowest_alt_ = std::min(lowest_alt_, ref_.geodetic.alt.data[i]);
  admissible_ = [this](const CameraGuess& g) { return admissible(g); };
  if (o.budget_s > 0) {
    const auto from = o.started == std::chrono::steady_clock::time_point{} ? t0 : o.started;
    deadline_ = from + std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(o.budget_s));
  }
  r_.stage_seconds.emplace_back("features_matching_s", seconds_since(t0));
}

std::vector<CameraGuess> CameraSearch::fit_pnp(const Correspondences& c, const std::vector<double>& focals,
                                               int iterations) const {
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<CameraGuess> fit = ransac_pnp(c, focals, W_, H_, o_.ransac_px, admissible_, iterations);
  ransac_s_ += seconds_since(t0);
  return fit;
}

bool CameraSearch::out_of_time() {
  if (!r_.stopped_at_budget && std::chrono::steady_clock::now() >= deadline_) r_.stopped_at_budget = true;
  return r_.stopped_at_budget;
}

bool CameraSearch::admissible(const CameraGuess& g) const {
  if (std::isfinite(o_.heading_prior_deg)) {
    cv::Matx33d R;  // world (ENU) to camera: its rows are the camera's axes
    cv::Rodrigues(g.rvec, R);
    Eigen::Matrix3d camera_to_enu;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) camera_to_enu(i, j) = R(j, i);
    const double az = camera::view_heading_deg(camera_to_enu);
    if (std::abs(geo::wrap_lon_diff_deg(az - o_.heading_prior_deg)) > o_.heading_tolerance_deg) return false;
  }
  if (o_.focal_prior_px > 0 && std::abs(std::log(g.f / o_.focal_prior_px)) > std::log(1 + o_.focal_prior_tolerance))
    return false;
  const geo::Geodetic c = frame_.enu_to_geodetic(centre_of(g));
  double floor_alt = lowest_alt_, lat = 0, lon = 0;
  if (const auto px = ref_.tile_pixel(c.lat_deg, c.lon_deg)) ref_.geodetic_at(px->x(), px->y(), lat, lon, floor_alt);
  return !std::isfinite(floor_alt) || c.alt_m > floor_alt;  // no surface heights known: no constraint
}

std::pair<int, double> CameraSearch::guided_and_decoy(const Projection& p) const {
  const std::array<int, 5> n = guided_match_counts<5>(
      p, fq_, knn_, lifted_, 8.0, {cv::Point2d(0, 0), cv::Point2d(48, 0), cv::Point2d(-48, 0), cv::Point2d(0, 48), cv::Point2d(0, -48)});
  return {n[0], (double(n[1]) + n[2] + n[3] + n[4]) / 4};
}

// `chance`: the chance level of the matching that produced `from`, called only when needed. A
// camera must explain half of the guided or rendered matches it was fitted to (not of the global
// ones: most of those are wrong on any view). Its focal must lie inside the range searched
// (inside_search_range): urban seed 1, scene 0, view 4 was trusted at 150 px (0.29 widths; the true
// focal 343 px), 100 m off, its 20 inliers bunched in 2% of the image.
bool CameraSearch::passes(const CameraGuess& g, const Correspondences& from, bool explain_half,
                          const std::function<double()>& chance, Candidate& out) {
  if (int(g.inliers.size()) < o_.min_inliers) return false;
  if (!inside_search_range(focal_grid(W_, o_), g.f)) {
    ++rejected_;
    return false;
  }
  if (explain_half && g.inliers.size() * 2 < from.size()) {
    ++refused_under_half_;
    return false;
  }
  if (!admissible(g)) {
    ++refused_below_surface_;
    return false;
  }
  out = Candidate{g, hull_fraction(g.inliers, from, W_, H_), 0, 0, 0};
  if (out.hull >= kMinHullFraction) out.chance = chance();
  if (out.hull >= kMinHullFraction && double(g.inliers.size()) >= kOverChance * out.chance) return true;
  ++rejected_;
  return false;
}

// The last rule, and the ranking: a camera is trusted only when the reference rendered from it
// matches the query, with at least `min_inliers` matches within 6 px of where it puts them
// (RenderMatcher::support). Right cameras on the urban seeds have 25 and more; the one wrong camera
// the other rules let through (seed 2027, 123 m off, 34 inliers against 6.75 by chance) had 4.
// Of the trusted cameras, the best supported one is the answer.
void CameraSearch::offer(const Candidate& c, int support) {
  if (support < o_.min_inliers) {
    ++rejected_;
    return;
  }
  if (cam_.valid() && support <= cam_support_) return;
  cam_ = c.camera;
  cam_support_ = support;
  r_.search_round = round_;
  r_.guided_matches = c.guided;
  r_.rendered_matches = c.rendered;
  r_.decoy_matches = c.chance;
  r_.inlier_hull_fraction = c.hull;
}

// PnP on the matches grown around camera `g`, at its focal: RANSAC's camera, or `g` itself when it
// explains more of them (OpenCV's RANSAC, used before ransac_at_focal, re-solved its best sample's
// inliers with EPnP, which on a few nearly coplanar points could land far off: urban seed 42,
// scene 0, view 2, 2 inliers of 33 where the camera the matches came from had 17).
CameraGuess CameraSearch::refit(const CameraGuess& g, const Correspondences& c) const {
  CameraGuess here = g;
  here.inliers = inliers_of(g, c, W_, H_, o_.ransac_px, &here.rms_px);
  const std::vector<CameraGuess> fit = fit_pnp(c, {g.f});
  return !fit.empty() && fit.front().inliers.size() > here.inliers.size() ? fit.front() : here;
}

// A seed grows by guided matching, first with a wide window (the seed may be rough), then a narrow
// one, then by matching against renderings from the camera with a window of 64 px (from a seed
// whose focal is 60% off, a few matches still fall in it), 16 and 6 px; every step re-fits PnP and
// refines. A wrong seed gathers only chance candidates, which no camera explains. Each rendering
// also measures the support of the camera it was rendered from, so a candidate costs no rendering
// of its own.
//
// `fitted_to`: the matches a seed from elsewhere than the global matches was fitted to (a screening
// rendering); it is refined on those and is not itself a candidate.
void CameraSearch::try_seed(const CameraGuess& s, const Correspondences* fitted_to) {
  const double px = o_.ransac_px;
  CameraGuess g = refine(s, fitted_to ? *fitted_to : global_, W_, H_, px);
  Candidate pending;  // the last camera of this seed that passed the tests, not yet offered
  bool has_pending = !fitted_to && passes(g, global_, false, [&] { return guided_and_decoy(Projection(g, W_, H_)).second; }, pending);
  bool pending_is_g = has_pending;
  for (const double radius : {24.0, 8.0}) {
    const Correspondences c = guided_matches(Projection(g, W_, H_), fq_, knn_, lifted_, radius);
    const CameraGuess fit = refit(g, c);
    if (int(fit.inliers.size()) < kMinSeedInliers) break;
    g = refine(fit, c, W_, H_, px);
    best_seen_ = std::max(best_seen_, int(g.inliers.size()));
    Candidate next;
    pending_is_g = passes(g, c, true, [&] { return guided_and_decoy(Projection(g, W_, H_)).second; }, next);
    if (pending_is_g) {
      next.guided = int(c.size());
      pending = next;
      has_pending = true;
    }
  }
  if (has_pending && !pending_is_g) {  // a later step moved on from it: it needs its own rendering
    offer(pending, rendered_->support(local_camera(pending.camera, W_, H_)));
    has_pending = false;
  }
  for (const double radius : {64.0, 16.0, RenderMatcher::kSupportPx, 0.0}) {
    const RenderMatcher::Pass p = rendered_->render(local_camera(g, W_, H_));
    if (has_pending) offer(pending, int(rendered_->matches(p, RenderMatcher::kSupportPx).size()));
    has_pending = false;
    if (radius == 0) break;  // the last rendering only measures support
    const Correspondences c = rendered_correspondences(*rendered_, p, radius);
    const CameraGuess fit = refit(g, c);
    if (int(fit.inliers.size()) < kMinSeedInliers) break;
    g = refine(fit, c, W_, H_, px);
    best_seen_ = std::max(best_seen_, int(g.inliers.size()));
    if (passes(g, c, true, [&] { return rendered_->chance(p, radius); }, pending)) {
      pending.rendered = int(c.size());
      has_pending = true;
    }
  }
}

// Seeds: the best few focal-grid cameras with clearly different focals (the best one is wrong when
// chance matches happen to agree), in two rounds, each tried in turn until one is trusted. Most
// views have enough right matches for a short RANSAC to find their camera among the top three
// focals. (Round 1 used to try all three and keep the best supported: stopping at the first trusted
// one halved a registered view's time for the same registrations, on urban 42 ideal, 7 web and
// 20261223 web: 19 of 24 views, mean GE 0.186 -> 0.174, 0.510 -> 0.510, 0.401 -> 0.436 m.) When
// none of those is trusted, the right matches can be as few as 1 in 20 (a parking lot whose cars
// moved: urban seed 42, scene 0, view 3, 16 of 321), and a triple is then clean once in ~8000
// draws. Among the 120 most distinctive matches (lowest ratio-test ratio) that view has 10 right
// ones, 1 in ~1700 draws; so the second round samples from those, 10000 draws per focal (the
// focals next to the true one each get their chance), ranks the cameras on all matches, and tries
// up to 12 of them without the focal spacing.
void CameraSearch::search_seeds(const Correspondences& distinctive) {
  const std::vector<double> grid = focal_grid(W_, o_);
  const auto seen_before = [&](const CameraGuess& s) {
    for (const CameraGuess& t : tried_)
      if (std::abs(std::log(s.f / t.f)) < 0.01 && (centre_of(s) - centre_of(t)).norm() < 1.0) return true;
    return false;
  };
  struct Round {
    const Correspondences* sample_from;
    int iterations;
    size_t max_seeds;
    bool spaced_focals;
  };
  for (const Round& round : {Round{&global_, 3000, 3, true}, Round{&distinctive, 10000, 12, false}}) {
    if (cam_.valid() || out_of_time()) break;
    ++round_;
    if (o_.on_stage)
      o_.on_stage(round.sample_from == &global_ ? "search round 1: RANSAC PnP on all " + std::to_string(global_.size()) +
                                                      " matches with a 3D point"
                                                : "search round 2: the 120 most distinctive matches");
    const auto t0 = std::chrono::steady_clock::now();
    std::vector<CameraGuess> hypotheses =
        fit_pnp(*round.sample_from, grid, round.iterations);
    if (round.sample_from != &global_) {  // inliers (indices) on all matches
      for (CameraGuess& h : hypotheses) h.inliers = inliers_of(h, global_, W_, H_, o_.ransac_px, &h.rms_px);
      std::stable_sort(hypotheses.begin(), hypotheses.end(),
                       [](const CameraGuess& a, const CameraGuess& b) { return a.inliers.size() > b.inliers.size(); });
    }
    if (!hypotheses.empty()) seed_inliers_ = std::max(seed_inliers_, int(hypotheses.front().inliers.size()));
    std::vector<CameraGuess> seeds;
    for (const CameraGuess& h : hypotheses) {
      if (int(h.inliers.size()) < kMinSeedInliers || seeds.size() == round.max_seeds) break;
      bool distinct = true;
      if (round.spaced_focals)
        for (const CameraGuess& s : seeds) distinct &= std::abs(std::log(h.f / s.f)) > std::log(1.15);
      if (distinct) seeds.push_back(h);
    }
    for (const CameraGuess& s : seeds) {
      if (cam_.valid()) break;  // trusted cameras are well supported
      if (out_of_time()) break;
      if (seen_before(s)) continue;
      tried_.push_back(s);
      try_seed(s);
    }
    r_.stage_seconds.emplace_back("search_round" + std::to_string(round_) + "_s", seconds_since(t0));
  }
}

// Upright P3P solutions (is_upright_drone_camera) at every focal of the grid, from random triples
// of the global and of the distinctive matches, ranked by their inliers among all global matches:
// one per cluster (centres within 20 m, headings within 20 degrees), most inliers first, then more
// ranked by guided matches over chance, then those of local triples ranked the same way (first
// those with a seed's inliers, then those with 4-5, then triples of the knn pairs their neighbours
// agree with most, consistent_pairs). On views
// whose right global matches are 2-10 of 250-400, RANSAC PnP returns a chance camera at every
// focal, while a camera near the true one is often among the first few dozen distinct upright
// solutions. A list is made only when the lists before it were screened in vain (the results are
// those of making them all first: each list draws from its own seeded generators).
void CameraSearch::upright_hypotheses(const Correspondences& distinctive,
                                      const std::function<bool(const std::vector<CameraGuess>&)>& screen,
                                      double& seconds) {
  auto t0 = std::chrono::steady_clock::now();
  const std::vector<double> grid = focal_grid(W_, o_);
  struct Scored {
    CameraGuess camera;
    int inliers;
    int guided_over_chance = 0;  // guided matches (8 px window) around it less their chance level
    Eigen::Vector3d centre;
    double heading;  // of the camera's x axis (level on an upright camera), radians from east
  };
  // The upright solutions of P3P on matches a, b, c of a pool (`solver`, at focal f) with lo to hi
  // inliers among `counted_on` go to `out`.
  const auto solve_triple = [&](const P3PSolver& solver, size_t a, size_t b, size_t c, double f,
                                const Correspondences& counted_on, int lo, int hi, std::vector<Scored>& out) {
    std::array<P3PPose, 4> poses;
    const int solutions = solver.solve(a, b, c, poses);  // none for a degenerate triple
    for (int s = 0; s < solutions; ++s) {
      const cv::Matx33d& R = poses[size_t(s)].R;
      if (!is_upright_drone_camera(R, kMaxRollDeg)) continue;
      int inliers = 0;
      for_each_inlier(Projection(R, poses[size_t(s)].t, f, W_, H_), counted_on, o_.ransac_px,
                      [&](size_t, double) { ++inliers; });
      if (inliers < lo || inliers > hi) continue;
      Scored sc{camera_guess(f, poses[size_t(s)]), inliers, 0, {}, 0};
      sc.centre = centre_of(sc.camera);
      sc.heading = std::atan2(R(0, 1), R(0, 0));
      if (admissible(sc.camera)) out.push_back(std::move(sc));
    }
  };
  std::vector<std::vector<Scored>> per_focal(grid.size());
  parallel_for_each_index(grid.size(), default_thread_count(), [&](size_t k) {
    const double f = grid[k];
    std::mt19937 rng(uint32_t(0x5eed + k));
    for (const Correspondences* pool : std::array<const Correspondences*, 2>{&global_, &distinctive}) {
      if (pool->size() < 4) continue;
      const P3PSolver solver(pool->obj, pool->img, f, W_ / 2.0, H_ / 2.0);
      std::uniform_int_distribution<size_t> pick(0, pool->size() - 1);
      for (int d = 0; d < kUprightDraws; ++d) {
        const size_t a = pick(rng), b = pick(rng), c = pick(rng);
        solve_triple(solver, a, b, c, f, global_, kMinSeedInliers, std::numeric_limits<int>::max(), per_focal[k]);
      }
    }
  });
  const auto flatten = [](std::vector<std::vector<Scored>> per) {
    std::vector<Scored> out;
    for (auto& v : per)
      for (auto& h : v) out.push_back(std::move(h));
    return out;
  };
  std::vector<Scored> all = flatten(std::move(per_focal));
  std::stable_sort(all.begin(), all.end(), [](const Scored& a, const Scored& b) { return a.inliers > b.inliers; });
  // Up to n more of `ranked`, in its order, each in a cluster of its own among `kept`.
  std::vector<const Scored*> kept;
  const auto keep_distinct = [&](const std::vector<const Scored*>& ranked, size_t n) {
    const size_t before = kept.size();
    for (const Scored* h : ranked) {
      if (kept.size() == before + n) break;
      bool duplicate = false;
      for (const Scored* k : kept) {
        const double dh = std::abs(std::remainder(h->heading - k->heading, 2 * M_PI));
        if ((h->centre - k->centre).norm() < 20 && dh < 20 * M_PI / 180) {
          duplicate = true;
          break;
        }
      }
      if (!duplicate) kept.push_back(h);
    }
  };
  // The hypotheses kept since the last call go to `screen`; true: stop (it found the camera).
  size_t screened = 0;
  const auto screen_new = [&] {
    seconds += seconds_since(t0);
    std::vector<CameraGuess> list;
    for (; screened < kept.size(); ++screened) list.push_back(kept[screened]->camera);
    const bool stop = screen(list);
    t0 = std::chrono::steady_clock::now();
    return stop;
  };
  std::vector<const Scored*> by_inliers;
  for (const Scored& h : all) by_inliers.push_back(&h);
  keep_distinct(by_inliers, kScreened);
  if (screen_new()) return;
  // Then kScreenedByGuided with most guided matches over chance around them. A hypothesis near the
  // true camera can have no more global inliers than hundreds of chance ones: on two failed views
  // of urban 7 and 42 web (1.7 and 29 m off) 6, ranks 123 of 366 and 4271 of 7303. Over chance,
  // its guided matches rank it first and third. Raw counts do not: cameras hundreds of metres up
  // see the whole tile in a corner and collect the most by chance. This list comes second, so that
  // a camera the first one finds is found as before.
  // `hypotheses` (in their order), most guided matches over chance first.
  const auto by_guided_over_chance = [&](std::vector<Scored>& hypotheses) {
    parallel_for_each_index(hypotheses.size(), default_thread_count(), [&](size_t i) {
      const Projection p(hypotheses[i].camera, W_, H_);
      const auto [guided, chance] = guided_and_decoy(p);
      hypotheses[i].guided_over_chance = guided - int(std::lround(chance));
    });
    std::vector<const Scored*> ranked;
    for (const Scored& h : hypotheses) ranked.push_back(&h);
    std::stable_sort(ranked.begin(), ranked.end(),
                     [](const Scored* a, const Scored* b) { return a->guided_over_chance > b->guided_over_chance; });
    return ranked;
  };
  keep_distinct(by_guided_over_chance(all), kScreenedByGuided);
  if (screen_new()) return;
  // Local triples: the second and third match among those whose 3D points lie within kLocalRadius
  // of the first's (horizontally). A view sees a few hundred metres of the tile, so its right
  // matches are close together in 3D, and a clean triple comes up ~(tile / footprint)^2 times as
  // often as from uniform draws. near_of(pool): per match of `pool`, the others whose 3D points lie
  // within kLocalRadius of its own (horizontally).
  const auto near_of = [](const Correspondences& pool) {
    std::vector<std::vector<size_t>> near(pool.size());
    for (size_t i = 0; i < pool.size(); ++i)
      for (size_t j = 0; j < pool.size(); ++j) {
        const double dx = pool.obj[i].x - pool.obj[j].x, dy = pool.obj[i].y - pool.obj[j].y;
        if (j != i && dx * dx + dy * dy < kLocalRadius * kLocalRadius) near[i].push_back(j);
      }
    return near;
  };
  const std::vector<std::vector<size_t>> near = near_of(global_);
  // P3P on `draws` local triples of `pool` per focal (rng seeded `seed` + focal index), keeping
  // cameras with lo to hi inliers among `counted_on`.
  const auto local_triples = [&](uint32_t seed, int draws, const Correspondences& pool,
                                 const std::vector<std::vector<size_t>>& near_in_pool,
                                 const Correspondences& counted_on, int lo, int hi) {
    std::vector<std::vector<Scored>> per(grid.size());
    if (pool.size() < 4) return per;
    parallel_for_each_index(grid.size(), default_thread_count(), [&](size_t k) {
      const double f = grid[k];
      const P3PSolver solver(pool.obj, pool.img, f, W_ / 2.0, H_ / 2.0);
      std::mt19937 rng(uint32_t(seed + k));
      std::uniform_int_distribution<size_t> pick(0, pool.size() - 1);
      for (int d = 0; d < draws; ++d) {
        const size_t a = pick(rng);
        const std::vector<size_t>& n = near_in_pool[a];
        if (n.size() < 2) continue;
        std::uniform_int_distribution<size_t> pick_near(0, n.size() - 1);
        const size_t b = n[pick_near(rng)], c = n[pick_near(rng)];
        solve_triple(solver, a, b, c, f, counted_on, lo, hi, per[k]);
      }
    });
    return per;
  };
  // Then the local triples' hypotheses, ranked the same way (urban 7 web, scene 5, view 2: the true
  // camera explains 6 of the global matches, and it is found from these, 1.1 m off), and last
  // those with 4 or 5 inliers (urban 31337 web, scene 0, view 3: the true camera explains 4).
  std::vector<Scored> local = flatten(
      local_triples(0x10ca1, kUprightDraws, global_, near, global_, kMinSeedInliers, std::numeric_limits<int>::max()));
  keep_distinct(by_guided_over_chance(local), kScreenedLocal);
  if (screen_new()) return;
  // Local triples again, twice as many, for cameras with fewer inliers than a seed needs (4 or 5):
  // on the failed views of the urban web sets the true camera explains 0-6 global matches, and
  // a camera near it no more than it does.
  std::vector<Scored> low =
      flatten(local_triples(0x10ca4, kLowDraws, global_, near, global_, kMinLowInliers, kMinSeedInliers - 1));
  keep_distinct(by_guided_over_chance(low), kScreenedLow);
  if (screen_new()) return;
  // Last, local triples of the knn pairs that their neighbours agree with most (consistent_pairs),
  // with a seed's inliers among those pairs: on views whose true camera explains 0-3 global
  // matches, a few dozen of its knn pairs are right, and they agree with each other.
  const Correspondences consistent = consistent_pairs();
  std::vector<Scored> agreeing = flatten(local_triples(0xc0215, kConsistentDraws, consistent, near_of(consistent),
                                                      consistent, kMinSeedInliers, std::numeric_limits<int>::max()));
  keep_distinct(by_guided_over_chance(agreeing), kScreenedConsistent);
  screen_new();
}

// The knn pairs (each reference keypoint with its 5 nearest query keypoints, no ratio test) that
// most pairs around them agree with, kConsistentPool of them. Two keypoints matched across the
// nadir-to-oblique gap are related, near them, by about a similarity: the ratio of their sizes and
// the difference of their orientations. A pair's neighbours (3D points within kConsistentRadius)
// agree with it when the similarity takes their reference offset to within 30% (+4 px) of their
// query offset (a query keypoint found on a stretched copy keeps that copy's size and orientation:
// the similarity is rough anyway). Right pairs agree with each other, wrong ones by chance: on two
// failed views of urban 555 web (scene 1 view 0, scene 0 view 0) 74 and 90 of 30490 and 26430
// pairs are right, and 34 and 38 of the 500 most agreed with.
Correspondences CameraSearch::consistent_pairs() const {
  struct Pair {
    size_t ref, query;
    Eigen::Vector2d at;  // its 3D point (horizontally) in units of kConsistentRadius
  };
  std::vector<Pair> pairs;
  for (size_t j = 0; j < knn_.size(); ++j)
    if (lifted_[j])
      for (const cv::DMatch& m : knn_[j]) pairs.push_back({j, size_t(m.trainIdx), lifted_[j]->head<2>() / kConsistentRadius});
  const auto cell_of = [](const Eigen::Vector2d& at) {
    return std::make_pair(long(std::floor(at.x())), long(std::floor(at.y())));
  };
  std::map<std::pair<long, long>, std::vector<size_t>> cells;  // pairs by cell, kConsistentRadius wide
  for (size_t k = 0; k < pairs.size(); ++k) cells[cell_of(pairs[k].at)].push_back(k);
  std::vector<int> agree(pairs.size(), 0);
  parallel_for_each_index(pairs.size(), default_thread_count(), [&](size_t k) {
    const Pair& a = pairs[k];
    const cv::KeyPoint &qa = fq_.keypoints[a.query], &ra = fr_.keypoints[a.ref];
    const double scale = double(qa.size) / ra.size, turn = double(qa.angle - ra.angle) * M_PI / 180;
    const double c = scale * std::cos(turn), s = scale * std::sin(turn);
    const auto [cx, cy] = cell_of(a.at);
    for (long x = cx - 1; x <= cx + 1; ++x)
      for (long y = cy - 1; y <= cy + 1; ++y) {
        const auto it = cells.find({x, y});
        if (it == cells.end()) continue;
        for (const size_t m : it->second) {
          const Pair& b = pairs[m];
          if (b.ref == a.ref || b.query == a.query || (b.at - a.at).squaredNorm() > 1) continue;
          const cv::Point2f &qb = fq_.keypoints[b.query].pt, &rb = fr_.keypoints[b.ref].pt;
          const double dx = double(rb.x) - ra.pt.x, dy = double(rb.y) - ra.pt.y, d = std::hypot(dx, dy);
          if (d < 3) continue;
          const double ex = double(qb.x) - qa.pt.x - (c * dx - s * dy), ey = double(qb.y) - qa.pt.y - (s * dx + c * dy);
          if (std::hypot(ex, ey) < 0.3 * scale * d + 4) ++agree[k];
        }
      }
  });
  std::vector<size_t> order(pairs.size());
  for (size_t k = 0; k < order.size(); ++k) order[k] = k;
  std::stable_sort(order.begin(), order.end(), [&](size_t x, size_t y) { return agree[x] > agree[y]; });
  Correspondences out;
  for (size_t k = 0; k < std::min(order.size(), kConsistentPool); ++k) {
    const Pair& p = pairs[order[k]];
    out.add(*lifted_[p.ref], fq_.keypoints[p.query].pt);
  }
  return out;
}

// The third round, when the first two found no camera: every upright hypothesis is screened by
// matching the query against the reference rendered from it, with the ratio test over the whole
// rendering and no window (the hypothesis may be tens of metres off; rendered from 15-30 m beside
// the true camera, 7-30 of 50-90 such matches are right on the failed urban views, against 0-8 of
// 250-400 global ones). PnP on those, at focals from half to twice the hypothesis' own, makes the
// seed; the usual growth and tests decide. Right hypotheses on those views went from 6-8 inliers to
// 57-62 in one hop; wrong ones stay at chance (0-6).
void CameraSearch::screen_upright_hypotheses(const Correspondences& distinctive) {
  // PnP on the matches against the rendering from `h`, over focals from half to twice its own.
  const auto screen = [&](const CameraGuess& h, Correspondences& c) {
    const RenderMatcher::Pass p =
        rendered_->render(local_camera(h, W_, H_), RenderMatcher::Mode::smoothed, false, /*screening=*/true);
    c = rendered_correspondences(*rendered_, p, std::numeric_limits<double>::infinity());
    std::vector<double> focals;  // within the range refine() keeps, so that hops cannot drift out of it
    for (int k = -3; k <= 3; ++k)
      if (const double f = h.f * std::pow(2.0, k / 3.0); f >= 0.25 * W_ && f <= 4.0 * W_) focals.push_back(f);
    const std::vector<CameraGuess> fit = fit_pnp(c, focals, 1000);
    return fit.empty() ? CameraGuess{} : fit.front();
  };
  // A hypothesis tens of metres off brings a few right matches; the rendering from the camera they
  // fit is nearer and brings more (one hop, as the growth of a seed does).
  struct Screened {
    CameraGuess fit;
    Correspondences c;
  };
  const auto screen_with_hop = [&](const CameraGuess& h) {
    Screened s;
    s.fit = screen(h, s.c);
    if (s.fit.valid() && int(s.fit.inliers.size()) >= kMinSeedInliers && int(s.fit.inliers.size()) < kScreenInliers)
      s.fit = screen(s.fit, s.c);
    return s;
  };
  // Screened kScreenedAtOnce at a time, one per thread: a screening (ray casting, SIFT, knn, PnP
  // over focals, each split over the cores with serial parts between) leaves cores idle. Their seeds
  // are then tried in the list's order, so the camera found is the one-at-a-time screening's (a
  // screening reads only what the search made before round 3; the renderings it shares are
  // behind RenderMatcher's locks, and OpenBLAS's OpenMP build makes concurrent calls wait).
  const size_t at_once =
      size_t(o_.screened_at_once > 0 ? o_.screened_at_once : std::max(1, std::min(kScreenedAtOnce, default_thread_count())));
  double hypotheses_s = 0;
  upright_hypotheses(
      distinctive,
      [&](const std::vector<CameraGuess>& hypotheses) {
        if (out_of_time()) return true;  // (also between lists: making one can take seconds)
        for (size_t i = 0; i < hypotheses.size(); i += at_once) {
          if (out_of_time()) return true;
          std::vector<Screened> screened(std::min(at_once, hypotheses.size() - i));
          parallel_for_each_index(screened.size(), int(screened.size()),
                                  [&](size_t k) { screened[k] = screen_with_hop(hypotheses[i + k]); });
          for (Screened& s : screened) {
            if (!s.fit.valid() || int(s.fit.inliers.size()) < kScreenInliers) continue;
            tried_.push_back(s.fit);
            try_seed(s.fit, &s.c);
            if (cam_.valid()) return true;
          }
        }
        return false;
      },
      hypotheses_s);
  r_.stage_seconds.emplace_back("search_round3_hypotheses_s", hypotheses_s);
}

PnpResult CameraSearch::run() {
  PnpResult r = search();
  if (truth_) r.true_camera = check_true_camera(r);
  return r;
}

// The true camera against the search's own matches and tests: the inliers it has among the global
// matches (a seed needs kMinSeedInliers), what guided matching and the rendering find around it,
// each with its chance level, as for a candidate.
TrueCameraCheck CameraSearch::check_true_camera(const PnpResult& found) {
  const auto t0 = std::chrono::steady_clock::now();
  if (knn_.empty()) match_knn();  // a search that stopped at too few matches made none
  LocalCamera c;
  c.K = truth_->K;
  c.cam_to_local = frame_.enu_to_ecef_rotation().transpose() * truth_->rotation();
  c.centre = frame_.ecef_to_enu(truth_->center());
  c.width = W_;
  c.height = H_;
  const Projection p(c);
  TrueCameraCheck t;
  for_each_inlier(p, global_, o_.ransac_px, [&](size_t, double) { ++t.global_inliers; });
  std::tie(t.guided_matches, t.guided_chance) = guided_and_decoy(p);
  const RenderMatcher::Pass pass = rendered_->render(c);
  t.render_support = int(rendered_->matches(pass, RenderMatcher::kSupportPx).size());
  t.render_chance = rendered_->chance(pass, RenderMatcher::kSupportPx);
  t.passes_render_test = t.render_support >= o_.min_inliers;
  if (found.ok) t.found_offset_m = (found.camera.center() - truth_->center()).norm();
  t.seconds = seconds_since(t0);
  return t;
}

void CameraSearch::match_knn() {
  if (fq_.keypoints.size() >= 5)
    knn_ = knn_match(fr_, fq_, 5);
}

PnpResult CameraSearch::search() {
  if (global_.size() < size_t(kMinSeedInliers)) {
    r_.failure = "too few matches with a known 3D point (" + std::to_string(global_.size()) + " of " +
                 std::to_string(r_.matches) + ")";
    return r_;
  }
  if (knn_.empty()) match_knn();
  std::vector<size_t> order(global_.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return global_ratio_[a] < global_ratio_[b]; });
  Correspondences distinctive;  // the 120 most distinctive matches (lowest ratio-test ratio)
  for (size_t k = 0; k < std::min<size_t>(order.size(), 120); ++k) {
    distinctive.obj.push_back(global_.obj[order[k]]);
    distinctive.img.push_back(global_.img[order[k]]);
  }
  search_seeds(distinctive);
  if (!cam_.valid() && !out_of_time()) {
    round_ = 3;
    if (o_.on_stage) o_.on_stage("search round 3: upright camera hypotheses screened by rendering the reference");
    const auto t0 = std::chrono::steady_clock::now();
    screen_upright_hypotheses(distinctive);
    r_.stage_seconds.emplace_back("search_round3_s", seconds_since(t0));
  }
  if (cam_.valid()) polish();
  return finish();
}

// The search fits and ranks cameras on smoothed matches with a loose ratio test (RenderMatcher),
// which find and verify cameras on a degraded reference but are coarser, and a fit on many of them
// takes in wrong ones within its 4 px: on the ideal urban seed-42 parking lot (scene 0, view 3) the
// camera came out 4.9 m off with a focal 5% long, against 0.5 m and 0.4% on the exact matches. So
// the camera found is fitted twice more to the exact matches against its own rendering (the images
// as they are, the global matches' ratio, 6 px). A fit replaces it when it passes every test, or
// when it explains half of those matches and its rendering matches the query at least as well: on
// ideal urban 31337 (scene 5, view 3) the search stopped 29 m back along the focal-distance
// ambiguity (focal 14% long, support 30), and 11 exact matches fit a camera 0.6 m from the true one
// (support 39, then 57), too few for the 15 inliers a candidate needs.
void CameraSearch::polish() {
  const auto t0 = std::chrono::steady_clock::now();
  for (int pass = 0; pass < kPolishPasses; ++pass) {
    const RenderMatcher::Pass p = rendered_->render(local_camera(cam_, W_, H_), RenderMatcher::Mode::exact);
    const Correspondences c = rendered_correspondences(*rendered_, p, RenderMatcher::kSupportPx);
    const CameraGuess fit = refit(cam_, c);
    if (int(fit.inliers.size()) < kMinSeedInliers) break;
    const CameraGuess g = refine(fit, c, W_, H_, o_.ransac_px);
    if (g.inliers.size() * 2 < c.size() || !admissible(g) || !inside_search_range(focal_grid(W_, o_), g.f)) break;
    const int support = rendered_->support(local_camera(g, W_, H_));
    Candidate polished;
    const bool candidate = support >= o_.min_inliers &&
                           passes(g, c, true, [&] { return rendered_->chance(p, RenderMatcher::kSupportPx); }, polished);
    if (!candidate && support < cam_support_) break;
    if (!candidate) polished = Candidate{g, hull_fraction(g.inliers, c, W_, H_), rendered_->chance(p, RenderMatcher::kSupportPx), 0, 0};
    cam_ = g;
    cam_support_ = support;
    r_.guided_matches = 0;
    r_.rendered_matches = int(c.size());
    r_.decoy_matches = polished.chance;
    r_.inlier_hull_fraction = polished.hull;
  }
  r_.stage_seconds.emplace_back("polish_s", seconds_since(t0));
}

PnpResult CameraSearch::finish() {
  PnpResult& r = r_;
  // The profile across rounds: RANSAC PnP, and the renderings' three parts (time and count).
  const RenderMatcher::Profile rp = rendered_->profile();
  r.stage_seconds.emplace_back("in_ransac_pnp_s", ransac_s_);
  r.stage_seconds.emplace_back("in_renderings_raycast_s", rp.raycast_s);
  r.stage_seconds.emplace_back("in_renderings_features_s", rp.features_s);
  r.stage_seconds.emplace_back("in_renderings_matching_s", rp.matching_s);
  r.renderings = rp.passes;
  best_seen_ = std::max(best_seen_, seed_inliers_);
  if (!cam_.valid() && r.stopped_at_budget) {
    char why[200];
    std::snprintf(why, sizeof why,
                  "the camera search stopped at its time budget (%.3g s) in round %d, with no camera found "
                  "(best %d inliers); a larger --budget-s (0: none) lets it go on", o_.budget_s, std::max(round_, 1),
                  best_seen_);
    r.failure = why;
    return r;
  }
  if (!cam_.valid() && tried_.empty()) {
    r.failure = "no camera with at least " + std::to_string(o_.min_inliers) + " PnP inliers (best " +
                std::to_string(seed_inliers_) + ")";
    return r;
  }
  if (!cam_.valid()) {
    const std::string min = std::to_string(o_.min_inliers), best = std::to_string(best_seen_);
    if (rejected_ > 0)
      r.failure = "no camera explains " + std::to_string(int(kOverChance)) +
                  "x more matches than chance, with inliers spread over the image and a rendering of the "
                  "reference that matches the query (best " + best + " inliers)";
    else if (refused_below_surface_ + refused_under_half_ > 0)  // refused before the chance tests (passes)
      r.failure = "no camera with at least " + min + " PnP inliers was kept: " + std::to_string(refused_under_half_) +
                  " fitted under half of the matches grown around them, " + std::to_string(refused_below_surface_) +
                  " were below the surface (best " + best + " inliers, guided matching included)";
    else
      r.failure = "no camera with at least " + min + " PnP inliers (best " + best + ", guided matching included)";
    return r;
  }
  // The last check: the rendering from the camera found must match the query in at least half as
  // many places as the camera has inliers. A camera fitted to repeated structure explains its own
  // matches but not the rest of the view: with a heading prior 180 degrees off (ctest
  // ADronePhotosExifAndDjiXmpAreShownAndUsedAsPriors) the search trusted one 355 m off with 113
  // inliers and a support of 25 (0.22); the right cameras of urban 1 and 42 ideal, 7 and 20261223
  // web (about 80) have 0.7 and more.
  // (Measured on renderings at full size, as it was made: half-size detection finds fewer matches.)
  const LocalCamera found = local_camera(cam_, W_, H_);
  if (rendered_->detects_at_half(found)) cam_support_ = rendered_->support(found, /*full_size=*/true);
  // The support measured again at full size must still pass the search's own rule: on urban
  // 20261227 season (scene 2, view 1, sift+sift-hardtfeat) a camera 176 m off was trusted with 21
  // inliers, a support of 15 or more at half size and of 11 at full size; the right cameras of the urban
  // and suburban tables in notes/epoch_gap.md have 19 and more.
  const std::string unconfirmed = render_confirmation_failure(int(cam_.inliers.size()), cam_support_, o_.min_inliers);
  if (!unconfirmed.empty()) {
    r.failure = unconfirmed;
    return r;
  }
  r.render_support = cam_support_;
  r.reprojection_px = cam_.rms_px;
  r.camera = to_pinhole(cam_, frame_, W_, H_);
  r.inliers = int(cam_.inliers.size());
  r.ok = true;
  return r;
}
}  // namespace

// Rows of a world-to-camera rotation are the camera axes in the local frame. Rolled by r at pitch p
// below the horizon, x.z = -sin r cos p and y.z = -cos r cos p; looking nearly straight down, roll
// and heading are the same rotation.
std::string render_confirmation_failure(int inliers, int render_support, int min_inliers) {
  if (render_support >= min_inliers && 2 * render_support >= inliers) return {};
  return "the camera found (" + std::to_string(inliers) + " inliers) is not confirmed by its rendering of the "
         "reference, which matches the query in only " + std::to_string(render_support) + " places (" +
         std::to_string(std::max(min_inliers, (inliers + 1) / 2)) + " needed)";
}

bool is_upright_drone_camera(const cv::Matx33d& R, double max_roll_deg) {
  if (!(R(2, 2) < -0.05)) return false;  // the optical axis below the horizon
  const double cos_pitch = std::sqrt(std::max(0.0, 1 - R(2, 2) * R(2, 2)));
  if (cos_pitch < 0.1) return true;
  return std::abs(std::atan2(-R(0, 2), -R(1, 2))) < max_roll_deg * M_PI / 180;
}

PnpResult estimate_pnp_unknown_focal(const cv::Mat& query, const ReferenceSurface& surface, const MatchOptions& o) {
  return CameraSearch(query, surface, nullptr, o).run();
}

PnpResult estimate_pnp_unknown_focal(const cv::Mat& query, const PreparedReference& ref, const MatchOptions& o,
                                     const camera::PinholeCamera* truth) {
  return CameraSearch(query, ref.surface(), &ref, o, truth).run();
}

PnpResult estimate_pnp_unknown_focal(const cv::Mat& query, const recon::GeoReference& ref, const MatchOptions& o) {
  return estimate_pnp_unknown_focal(query, ReferenceSurface(ref), o);
}

std::optional<CameraFit> fit_camera_to_points(const std::vector<cv::Point2f>& pixels,
                                              const std::vector<Eigen::Vector3d>& ecef, int W, int H,
                                              const geo::EarthModel& earth, int min_inliers, double px) {
  if (pixels.size() != ecef.size()) fail("fit_camera_to_points: pixels and points differ in number");
  if (ecef.size() < 6) return std::nullopt;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& X : ecef) mean += X;
  mean /= double(ecef.size());
  const geo::EnuFrame frame(earth.to_geodetic(mean), earth);  // small coordinates for OpenCV
  Correspondences c;
  for (size_t i = 0; i < ecef.size(); ++i) c.add(frame.ecef_to_enu(ecef[i]), pixels[i]);
  // The points come from a registration, so most are right: a short RANSAC per focal suffices.
  const std::vector<CameraGuess> fits =
      ransac_pnp(c, focal_grid(W), W, H, px, [](const CameraGuess&) { return true; }, 200);
  if (fits.empty()) return std::nullopt;
  CameraGuess g = fits.front();
  for (int round = 0; round < 3; ++round) g = refine(g, c, W, H, px);  // re-selects its inliers each time
  // A camera that explains a minority of the points, or whose focal ran to the end of the search
  // range, is some camera, not the query's (a homography's transfer on an urban view gives such).
  const std::vector<double> grid = focal_grid(W);
  if (int(g.inliers.size()) < min_inliers || g.inliers.size() * 2 < c.size() || !inside_search_range(grid, g.f))
    return std::nullopt;
  return CameraFit{to_pinhole(g, frame, W, H), int(g.inliers.size()), int(c.size()), g.rms_px};
}

io::LatLonMap raycast_onto_reference(const camera::PinholeCamera& cam, const recon::GeoReference& ref) {
  return raycast_onto_reference(cam, ReferenceSurface(ref));
}

io::LatLonMap raycast_onto_reference(const camera::PinholeCamera& cam, const ReferenceSurface& surface) {
  const recon::GeoReference& ref = surface.reference();
  const geo::EnuFrame& frame = surface.frame();
  io::LatLonMap m = io::LatLonMap::unknown(cam.width, cam.height);
  LocalCamera local;
  local.K = cam.K;
  local.cam_to_local = frame.enu_to_ecef_rotation().transpose() * cam.rotation();
  local.centre = frame.ecef_to_enu(cam.center());
  local.width = cam.width;
  local.height = cam.height;
  surface.cast_pixels(local, [&](int u, int v, const raycast::Hit& h) {
    const geo::Geodetic g = ref.earth.to_geodetic(frame.enu_to_ecef(h.point));
    m.lat(v, u) = g.lat_deg;
    m.lon(v, u) = g.lon_deg;
    m.alt(v, u) = g.alt_m;
    m.valid(v, u) = 1;
  });
  return m;
}

}  // namespace skyreg::match
