// Google Benchmark: recon post-processing on a 512x384 pair (focal + warp + transfer; with the
// query focal and the Procrustes relative pose, the paper's whole post-processing; and the
// geo-anchored fit), one thread, from oracle point maps of a synthetic suburban pair.
#include <benchmark/benchmark.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/features2d.hpp>

#include <filesystem>
#include <random>

#include "skyreg/match/descriptor_matching.hpp"
#include "skyreg/match/knn.hpp"
#include "skyreg/match/p3p.hpp"
#include "skyreg/recon/focal.hpp"
#include "skyreg/recon/pointmaps.hpp"
#include "skyreg/synth/cameras.hpp"
#include "skyreg/synth/render.hpp"

using namespace skyreg;

namespace {
struct Pair {
  recon::GeoReference ref;
  io::LatLonMap truth;
  recon::PointMaps maps;
  Pair() {
    const synth::World w(synth::preset_by_name("suburban"), 2, synth::locations()[0]);
    const synth::Renderer r(w, geo::EarthModel::sphere(), 1);
    std::mt19937_64 rng(2);
    double alt = 0;
    const synth::Pose sp = synth::satellite_pose(w, rng, alt);
    const synth::Pose dp = synth::suburban_drone_pose(w, r.scene(), rng, 40);
    Eigen::Matrix3d K;
    K << 400, 0, 256, 0, 400, 192, 0, 0, 1;
    const auto sat = r.render(r.camera_from_enu(sp.center, sp.cam_to_enu, K, 512, 384), synth::satellite_lighting(1), 1);
    const camera::PinholeCamera drone_camera = r.camera_from_enu(dp.center, dp.cam_to_enu, K, 512, 384);
    const auto drone = r.render(drone_camera, synth::drone_lighting(1), 1);
    ref.bgr = sat.bgr;
    ref.camera = sat.camera;
    ref.ecef = Raster<Eigen::Vector3d>(384, 512, Eigen::Vector3d::Constant(std::nan("")));
    ref.valid = sat.gps.valid;
    for (size_t i = 0; i < ref.ecef.size(); ++i)
      ref.ecef.data[i] = sat.gps.valid.data[i]
                             ? ref.earth.to_ecef({sat.gps.lat.data[i], sat.gps.lon.data[i], sat.gps.alt.data[i]})
                             : Eigen::Vector3d::Constant(std::nan(""));
    ref.update_geodetic();
    truth = drone.gps;
    maps = recon::make_backbone("noisy:depth=0.002,seed=1")->predict({drone.bgr, &ref, &truth});
    // X^{q,q}, the query in its own camera frame (what the second pass on (query, reference) predicts).
    const Eigen::Matrix3d Rt = drone_camera.rotation().transpose();
    maps.query_self_points.assign(truth.lat.size(), Eigen::Vector3f::Constant(std::nanf("")));
    for (size_t i = 0; i < truth.lat.size(); ++i)
      if (truth.valid.data[i])
        maps.query_self_points[i] =
            (Rt * (ref.earth.to_ecef({truth.lat.data[i], truth.lon.data[i], truth.alt.data[i]}) - drone_camera.center()))
                .cast<float>();
  }
};
Pair& pair() {
  static Pair p;
  return p;
}
}  // namespace

static void BM_FocalRobust512x384(benchmark::State& s) {
  Pair& p = pair();
  std::vector<float> xyz(3 * p.maps.ref_points.size());
  for (size_t i = 0; i < p.maps.ref_points.size(); ++i)
    for (int k = 0; k < 3; ++k) xyz[3 * i + k] = p.maps.ref_points[i][k];
  for (auto _ : s) benchmark::DoNotOptimize(recon::focal_robust({512, 384, xyz.data(), nullptr}, {256, 192}));
}
BENCHMARK(BM_FocalRobust512x384)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_ProjectionPath512x384(benchmark::State& s) {  // focal + warp + transfer
  Pair& p = pair();
  for (auto _ : s) benchmark::DoNotOptimize(recon::transfer_by_projection(p.maps, p.ref));
}
BENCHMARK(BM_ProjectionPath512x384)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_AnchoredPath512x384(benchmark::State& s) {  // robust similarity + transfer
  Pair& p = pair();
  for (auto _ : s) benchmark::DoNotOptimize(recon::transfer_geo_anchored(p.maps, p.ref));
}
BENCHMARK(BM_AnchoredPath512x384)->Unit(benchmark::kMillisecond)->UseRealTime();

// The recon post-processing as the issue lists it: the reference focal from X^{r,r}, the relative
// pose by Procrustes (X^{q,q} onto X^{q,r}), the warp and the geodetic transfer.
static void BM_FocalProcrustesWarpTransfer512x384(benchmark::State& s) {
  Pair& p = pair();
  for (auto _ : s) {
    benchmark::DoNotOptimize(recon::relative_pose(p.maps));
    benchmark::DoNotOptimize(recon::transfer_by_projection(p.maps, p.ref));
  }
}
BENCHMARK(BM_FocalProcrustesWarpTransfer512x384)->Unit(benchmark::kMillisecond)->UseRealTime();

// The same with the query focal from X^{q,q} too: everything the paper computes (Sec. 3.2-3.3).
static void BM_PaperPostProcessingWithQueryFocal512x384(benchmark::State& s) {
  Pair& p = pair();
  for (auto _ : s) {
    benchmark::DoNotOptimize(recon::focal_of_query(p.maps));
    benchmark::DoNotOptimize(recon::relative_pose(p.maps));
    benchmark::DoNotOptimize(recon::transfer_by_projection(p.maps, p.ref));
  }
}
BENCHMARK(BM_PaperPostProcessingWithQueryFocal512x384)->Unit(benchmark::kMillisecond)->UseRealTime();

static void BM_RelativePose512x384(benchmark::State& s) {  // Procrustes alone
  Pair& p = pair();
  for (auto _ : s) benchmark::DoNotOptimize(recon::relative_pose(p.maps));
}
BENCHMARK(BM_RelativePose512x384)->Unit(benchmark::kMillisecond)->UseRealTime();

// mast3r-pnp's matching: reciprocal nearest neighbours of 24-dim descriptors (MASt3R's size, from the
// oracle-desc backbone) on the 512x384 pair, coarse to fine (stride 4) against the same search over
// every pixel (stride 1: the brute-force baseline, in this run).
static void BM_ReciprocalMatches512x384(benchmark::State& s) {
  Pair& p = pair();
  static const recon::PointMaps d = recon::make_backbone("oracle-desc:dim=24,noise=0.3")->predict({p.ref.bgr, &p.ref, &p.truth});
  match::ReciprocalOptions o;
  o.coarse = int(s.range(0));
  size_t n = 0;
  for (auto _ : s) n = match::reciprocal_matches(d.query_desc, d.ref_desc, o).query.size();
  s.counters["matches"] = double(n);
}
BENCHMARK(BM_ReciprocalMatches512x384)->Arg(4)->Arg(2)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// Keypoint matching's k nearest neighbours (k = 2, the ratio test's) of 8000 query against 8000
// reference 128-dim descriptors (a query's and a rendering's SIFT cap): cv::BFMatcher (arg 0, the
// matcher before) against match::knn_match (arg 1), the same results.
static void BM_KnnMatch8000x8000(benchmark::State& s) {
  static const std::pair<cv::Mat, cv::Mat> d = [] {
    cv::Mat a(8000, 128, CV_32F), b(8000, 128, CV_32F);
    cv::RNG rng(3);
    rng.fill(a, cv::RNG::UNIFORM, 0.0, 64.0);
    rng.fill(b, cv::RNG::UNIFORM, 0.0, 64.0);
    return std::make_pair(a, b);
  }();
  const cv::Mat &q = d.first, &t = d.second;
  std::vector<std::vector<cv::DMatch>> out;
  for (auto _ : s) {
    if (s.range(0) == 0) cv::BFMatcher(cv::NORM_L2).knnMatch(q, t, out, 2);
    else out = match::knn_match(q, t, 2, false);
  }
  s.counters["queries"] = double(out.size());
}
BENCHMARK(BM_KnnMatch8000x8000)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond)->UseRealTime();

// P3P on one triple: OpenCV's solveP3P (AP3P; arg 0), which pnp-dem's RANSAC called through
// solvePnPRansac, against match::P3PSolver (OpenGV's Kneip solver; arg 1), which it calls now.
static void BM_P3P(benchmark::State& s) {
  static const std::pair<std::vector<cv::Point3d>, std::vector<cv::Point2d>> pool = [] {
    std::vector<cv::Point3d> X;
    std::vector<cv::Point2d> x;
    cv::RNG rng(5);
    for (int i = 0; i < 300; ++i) {  // a camera 100 m above ground points, looking straight down
      const cv::Point3d p(rng.uniform(-60.0, 60.0), rng.uniform(-45.0, 45.0), rng.uniform(0.0, 10.0));
      X.push_back(p);
      x.emplace_back(700 * p.x / (100 - p.z) + 512, 700 * p.y / (100 - p.z) + 384);
    }
    return std::make_pair(X, x);
  }();
  const cv::Matx33d K(700, 0, 512, 0, 700, 384, 0, 0, 1);
  const match::P3PSolver solver(pool.first, pool.second, 700, 512, 384);
  std::array<match::P3PPose, 4> poses;
  size_t i = 0, solutions = 0;
  for (auto _ : s) {
    const size_t a = i % 300, b = (i + 101) % 300, c = (i + 203) % 300;
    ++i;
    if (s.range(0) == 0) {
      std::vector<cv::Mat> rv, tv;
      solutions += size_t(cv::solveP3P(std::vector<cv::Point3d>{pool.first[a], pool.first[b], pool.first[c]},
                                       std::vector<cv::Point2d>{pool.second[a], pool.second[b], pool.second[c]}, K,
                                       cv::noArray(), rv, tv, cv::SOLVEPNP_AP3P));
    } else {
      solutions += size_t(solver.solve(a, b, c, poses));
    }
  }
  s.counters["solutions_per_triple"] = double(solutions) / double(std::max<size_t>(i, 1));
}
BENCHMARK(BM_P3P)->Arg(0)->Arg(1)->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
