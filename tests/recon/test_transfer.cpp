// Point-map registration on synthetic data with exact ground truth: the oracle backbone through
// both transfer paths must land within half a metre; the noisy backbone degrades with its noise.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <filesystem>
#include <functional>
#include <random>

#include "skyreg/core/error.hpp"
#include "skyreg/eval/protocol.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/recon/pointmaps.hpp"
#include "skyreg/synth/generator.hpp"
#include "test_util.hpp"

using namespace skyreg;
using namespace skyreg::recon;

namespace {
std::string make_data(const std::string& preset) {
  synth::SynthOptions o;
  o.preset = preset;
  o.views = 2;
  o.width = 128;
  o.height = 96;
  o.tile_px = 250;
  o.seed = 5;
  o.progress = false;
  o.out = test::temp_path("transfer", preset);
  if (!std::filesystem::exists(o.out + "/manifest.json")) synth::run_synth(o);
  return o.out;
}

struct Case {
  GeoReference ref;
  io::LatLonMap truth;
  cv::Mat query;
};

Case load_case(const std::string& preset, int pair) {
  const std::string d = make_data(preset);
  const auto m = io::read_json(d + "/manifest.json");
  const auto& p = m["pairs"][size_t(pair)];
  Case c;
  const std::string ref = d + "/" + p["reference"].get<std::string>();
  if (preset == "suburban") {
    const std::string img = std::filesystem::path(ref).parent_path().parent_path().string() + "/GT_Sat_Images/" +
                            std::filesystem::path(ref).stem().string() + ".png";
    c.ref = load_frame_reference(img, ref, geo::EarthModel::sphere());
    c.truth = io::gps_from_frame(io::read_frame_npz(d + "/" + p["query"].get<std::string>()), geo::EarthModel::sphere());
  } else {
    c.ref = load_tile_reference(ref, std::filesystem::path(ref).parent_path().string() + "/dsm.tif",
                                geo::EarthModel::sphere());
    c.truth = io::read_eval_npz(d + "/" + p["query"].get<std::string>()).gps;
  }
  c.query = io::read_image_bgr(d + "/" + p["query_image"].get<std::string>());
  return c;
}

double ge(const io::LatLonMap& truth, const Transfer& t) { return eval::evaluate_dense(truth, t.latlon).median_m; }
}  // namespace

TEST(Transfer, OracleOnOrthographicTilesIsExactOnBothPaths) {
  for (int pair = 0; pair < 2; ++pair) {
    const Case c = load_case("demo", pair);
    const auto oracle = make_backbone("oracle");
    const PointMaps p = oracle->predict({c.query, &c.ref, &c.truth});
    const Transfer proj = transfer_by_projection(p, c.ref), anch = transfer_geo_anchored(p, c.ref);
    EXPECT_LT(ge(c.truth, anch), 0.5) << anch.model;
    EXPECT_LT(ge(c.truth, proj), 0.5) << proj.model;
    EXPECT_GT(proj.valid, c.truth.lat.size() / 2);
    EXPECT_NEAR(anch.anchor.scale, 1.0, 1e-6);
    std::printf("demo pair %d: projection %.3f m (%s), anchored %.3f m\n", pair, ge(c.truth, proj), proj.model.c_str(),
                ge(c.truth, anch));
  }
}

TEST(Transfer, OracleOnPerspectiveReferencesIsExactOnBothPaths) {
  const Case c = load_case("suburban", 0);
  const PointMaps p = make_backbone("oracle")->predict({c.query, &c.ref, &c.truth});
  const Transfer proj = transfer_by_projection(p, c.ref), anch = transfer_geo_anchored(p, c.ref);
  EXPECT_NEAR(proj.focal_px / c.ref.camera->K(0, 0), 1.0, 1e-3);  // the focal is recovered from X^{r,r}
  EXPECT_LT(ge(c.truth, proj), 0.5);
  EXPECT_LT(ge(c.truth, anch), 0.5);
}

// Another drone view as the perspective reference: it does not see all the query sees (ground
// behind buildings from its side). A hidden query point took the lat/lon of what hides it, marked
// valid (p95 19 m at 512x384); it is now invalid, and one at a depth edge takes the side at its depth.
TEST(Transfer, PointsHiddenFromAPerspectiveReferenceAreNotGivenItsLatLon) {
  const std::string d = make_data("suburban");
  const auto m = io::read_json(d + "/manifest.json");
  const std::string q = d + "/" + m["pairs"][0]["query"].get<std::string>(), r = d + "/" + m["pairs"][1]["query"].get<std::string>();
  Case c;
  c.ref = load_frame_reference(d + "/" + m["pairs"][1]["query_image"].get<std::string>(), r, geo::EarthModel::sphere());
  c.truth = io::gps_from_frame(io::read_frame_npz(q), geo::EarthModel::sphere());
  c.query = io::read_image_bgr(d + "/" + m["pairs"][0]["query_image"].get<std::string>());
  const PointMaps p = make_backbone("oracle")->predict({c.query, &c.ref, &c.truth});
  const Transfer t = transfer_by_projection(p, c.ref);
  const eval::DenseResult e = eval::evaluate_dense(c.truth, t.latlon);
  std::printf("drone view as reference: %zu of %zu pixels valid, median %.3f m, p95 %.3f m, max %.1f m\n", t.valid,
              c.truth.lat.size(), e.median_m, e.p95_m, e.max_m);
  EXPECT_LT(e.median_m, 0.1);
  EXPECT_LT(e.p95_m, 3.0);  // 13.6 m when hidden points took the lat/lon of what hides them
  EXPECT_LT(e.max_m, 5.0);  // 32.5 m
  EXPECT_GT(t.valid, 400u);  // the views overlap on 5% of the query
}

// A perspective reference whose file means something else than a frame does is refused, not used:
// depth in millimetres, inverse depth, a nodata sentinel, a camera that looks up (radians for
// degrees), a K that is not the frame's centred one, a cam2world of another camera, another Earth.
TEST(Reference, PerspectiveFramesThatMeanSomethingElseAreRefused) {
  const std::string d = make_data("suburban");
  const auto m = io::read_json(d + "/manifest.json");
  const std::string ref = d + "/" + m["pairs"][0]["reference"].get<std::string>();
  const std::string img = std::filesystem::path(ref).parent_path().parent_path().string() + "/GT_Sat_Images/" +
                          std::filesystem::path(ref).stem().string() + ".png";
  const io::FrameNpz f = io::read_frame_npz(ref);
  ASSERT_TRUE(f.earth && f.earth->is_sphere());  // synth states its model
  EXPECT_NO_THROW(load_frame_reference(img, ref, geo::EarthModel::sphere()));
  EXPECT_NE(test::error_of([&] { load_frame_reference(img, ref, geo::EarthModel::wgs84()); }).find("give --earth sphere"),
            std::string::npos);
  const auto matrix = [](const auto& M) {  // row-major, as numpy stores it
    std::vector<double> v;
    for (int r = 0; r < M.rows(); ++r)
      for (int c = 0; c < M.cols(); ++c) v.push_back(M(r, c));
    return io::NdArray::from_vector(v, {int64_t(M.rows()), int64_t(M.cols())});
  };
  const auto variant = [&](const std::string& name, const std::function<void(io::FrameNpz&)>& edit,
                           const std::function<void(io::NpzWriter&)>& extra = nullptr) {
    io::FrameNpz g = f;
    edit(g);
    const std::string path = test::temp_path("transfer", name + ".npz");
    io::write_frame_npz(path, g, false);
    if (extra) {  // the frame's arrays and more
      io::NpzReader z(path);
      io::NpzWriter w(path, false);
      for (const auto& k : z.keys()) w.add(k, z.read(k));
      extra(w);
      w.close();
    }
    return test::error_of([&] { load_frame_reference(img, path, geo::EarthModel::sphere()); });
  };
  EXPECT_NE(variant("mm", [](io::FrameNpz& g) { for (double& z : g.depth.data) z *= 1000; }).find("km below the Earth's surface"),
            std::string::npos);
  EXPECT_NE(variant("inverse", [](io::FrameNpz& g) { for (double& z : g.depth.data) z = 1 / z; }).find("median depth"),
            std::string::npos);
  EXPECT_NE(variant("sentinel", [](io::FrameNpz& g) {
              for (size_t i = 0; i < g.depth.size() / 10; ++i) g.depth.data[i] = 1e10;
            }).find("a nodata value?"),
            std::string::npos);
  EXPECT_EQ(variant("zero_nodata", [](io::FrameNpz& g) {
              for (size_t i = 0; i < g.depth.size() / 10; ++i) g.depth.data[i] = 0;
            }), "");
  EXPECT_NE(variant("radians", [](io::FrameNpz& g) { g.rot_euler_xyz_deg *= M_PI / 180; }).find("above the horizon"),
            std::string::npos);
  const camera::PinholeCamera cam = f.camera();
  Eigen::Matrix3d off = cam.K;
  off(0, 2) += 40;  // a crop's principal point
  EXPECT_NE(variant("off_centre", [](io::FrameNpz&) {}, [&](io::NpzWriter& w) { w.add("intrinsics", matrix(off)); })
                .find("principal point is the image centre"),
            std::string::npos);
  EXPECT_EQ(variant("same_K", [](io::FrameNpz&) {}, [&](io::NpzWriter& w) { w.add("intrinsics", matrix(cam.K)); }),
            "");
  const Eigen::Matrix4d w2c = cam.cam2world.inverse();
  EXPECT_NE(variant("w2c", [](io::FrameNpz&) {}, [&](io::NpzWriter& w) { w.add("cam2world", matrix(w2c)); })
                .find("world-to-camera"),
            std::string::npos);
}

TEST(Transfer, NoisyBackboneDegradesSmoothlyAndScaleDoesNotMatter) {
  const Case c = load_case("demo", 0);
  double last = -1;
  for (double rot : {0.0, 0.5, 2.0}) {
    const auto b = make_backbone("noisy:scale=3.5,rot_deg=" + std::to_string(rot) + ",depth=0.002,outliers=0.05,seed=1");
    const PointMaps p = b->predict({c.query, &c.ref, &c.truth});
    const double e = ge(c.truth, transfer_geo_anchored(p, c.ref));
    EXPECT_GT(e, last) << rot;
    last = e;
  }
  EXPECT_GT(last, 2.0);
  const PointMaps scaled = make_backbone("noisy:scale=0.01")->predict({c.query, &c.ref, &c.truth});
  EXPECT_LT(ge(c.truth, transfer_geo_anchored(scaled, c.ref)), 0.5);  // an unknown metric scale is fitted
  EXPECT_THROW(make_backbone("noisy:wobble=1"), Error);
  EXPECT_THROW(make_backbone("mast3r"), Error);
}

TEST(Transfer, ATileReconstructedInPerspectiveUsesThePinholeModel) {
  // A network sees a tile as a photograph: its X^{r,r} follows a pinhole. The projection path must
  // then use the pinhole (not the orthographic) model and send query points to the right pixels.
  const Case c = load_case("demo", 0);
  PointMaps p;
  p.ref_width = c.ref.width();
  p.ref_height = c.ref.height();
  const double f = 300, cx = p.ref_width / 2.0, cy = p.ref_height / 2.0;
  for (int v = 0; v < p.ref_height; ++v)
    for (int u = 0; u < p.ref_width; ++u) {
      const double z = 50 + 0.2 * u + 0.1 * v;  // not a constant depth: no orthographic model fits
      p.ref_points.emplace_back(float((u - cx) * z / f), float((v - cy) * z / f), float(z));
    }
  p.query_width = 3;
  p.query_height = 1;
  const int pix[3][2] = {{40, 60}, {120, 30}, {200, 180}};
  for (const auto& q : pix) p.query_points.push_back(p.ref_points[size_t(q[1]) * p.ref_width + q[0]]);
  const Transfer t = transfer_by_projection(p, c.ref);
  EXPECT_EQ(t.model.rfind("pinhole", 0), 0u) << t.model;
  EXPECT_NEAR(t.focal_px, f, 0.5);
  for (int k = 0; k < 3; ++k) {
    ASSERT_TRUE(t.latlon.valid.data[size_t(k)]);
    EXPECT_NEAR(t.latlon.lat.data[size_t(k)], c.ref.geodetic.lat(pix[k][1], pix[k][0]), 1e-7);
    EXPECT_NEAR(t.latlon.lon.data[size_t(k)], c.ref.geodetic.lon(pix[k][1], pix[k][0]), 1e-7);
  }
}

// A 16-bit or float tile (common for satellite products) is stretched to 8 bits as QGIS shows it
// (2nd-98th percentile over all bands), not saturated to white. Here the deep bands are an affine
// image of the 8-bit tile, so the stretched image must follow the 8-bit one linearly; a float tile's
// nodata and NaN pixels must not move the stretch.
TEST(Reference, DeepTilesAreStretchedToEightBitsNotSaturated) {
  const std::string d = make_data("urban");
  const auto m = io::read_json(d + "/manifest.json");
  const std::string tif = d + "/" + m["pairs"][0]["reference"].get<std::string>();
  const std::string dsm = std::filesystem::path(tif).parent_path().string() + "/dsm.tif";
  const GeoReference eight = load_tile_reference(tif, dsm, geo::EarthModel::sphere());
  io::GeoRaster tile = io::read_georeferenced(tif);
  ASSERT_EQ(tile.bands[0].depth(), CV_8U);
  for (const int depth : {CV_16U, CV_32F}) {
    io::GeoRaster deep = tile;
    deep.bands.clear();
    for (const cv::Mat& b : tile.bands) {
      cv::Mat x;
      b.convertTo(x, depth, 40.0, 1000.0);  // 1000-11200: any 8-bit conversion without a stretch saturates
      deep.bands.push_back(x);
    }
    if (depth == CV_32F) {  // a corner of nodata and a NaN stripe
      deep.nodata = -9999.0;
      for (cv::Mat& b : deep.bands) {
        b(cv::Rect(0, 0, 20, 20)).setTo(-9999.0);
        b.row(40).setTo(std::nan(""));
      }
    }
    const std::string path = test::temp_path("transfer", depth == CV_16U ? "tile16.tif" : "tile32f.tif");
    io::write_geotiff(path, deep);
    const GeoReference r = load_tile_reference(path, dsm, geo::EarthModel::sphere());
    ASSERT_EQ(r.bgr.type(), CV_8UC3);
    cv::Mat a, b, mask(r.bgr.size(), CV_8U, cv::Scalar(255));
    mask(cv::Rect(0, 0, 20, 20)).setTo(0);
    mask.row(40).setTo(0);
    eight.bgr.reshape(1).convertTo(a, CV_64F);
    r.bgr.reshape(1).convertTo(b, CV_64F);
    cv::Mat mask3;
    cv::merge(std::vector<cv::Mat>{mask, mask, mask}, mask3);
    mask3 = mask3.reshape(1);
    // Pearson correlation over the kept pixels, and no more saturation than the 2% + 2% clipped.
    cv::Scalar ma, sa, mb, sb;
    cv::meanStdDev(a, ma, sa, mask3);
    cv::meanStdDev(b, mb, sb, mask3);
    cv::Mat prod = (a - ma[0]).mul(b - mb[0]);
    const double corr = cv::mean(prod, mask3)[0] / (sa[0] * sb[0]);
    EXPECT_GT(corr, 0.97) << depth;
    const double white = double(cv::countNonZero((b == 255) & mask3)) / cv::countNonZero(mask3);
    EXPECT_LT(white, 0.05) << depth;
    EXPECT_GT(sb[0], 40.0) << depth;  // the stretch spreads the image over the 8-bit range
  }
}

// The paper's relative pose: a known similarity from X^{q,q} to X^{q,r} is recovered, with
// non-finite pixels and zero-confidence ones (here wrong) left out.
TEST(Transfer, RelativePoseRecoversAKnownSimilarityFromTheQuerysOwnPointMap) {
  PointMaps p;
  p.query_width = 40;
  p.query_height = 30;
  const Eigen::Matrix3d R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  const Eigen::Vector3d t(5, -3, 40);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> d(-1, 1);
  for (int i = 0; i < 40 * 30; ++i) {
    const Eigen::Vector3d self(d(rng), d(rng), 5 + d(rng));
    Eigen::Vector3d in_ref = 3.0 * (R * self) + t;
    float conf = 2.0f;
    if (i % 10 == 0) {
      in_ref += Eigen::Vector3d(50, 0, 0);  // wrong, and known to be
      conf = 0.0f;
    }
    p.query_self_points.push_back(self.cast<float>());
    p.query_points.push_back(i % 17 == 0 ? Eigen::Vector3f::Constant(std::nanf("")) : Eigen::Vector3f(in_ref.cast<float>()));
    p.query_conf.push_back(conf);
  }
  const Similarity s = relative_pose(p);
  EXPECT_NEAR(s.scale, 3.0, 1e-4);
  EXPECT_LT((s.R - R).norm(), 1e-4);
  EXPECT_LT((s.t - t).norm(), 1e-3);
  p.query_self_points.pop_back();
  EXPECT_THROW(relative_pose(p), Error);
}
