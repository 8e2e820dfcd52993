// Training pairs: listing, the ground-truth frame (Eq. 7), and augmented samples.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include <Eigen/Dense>

#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/recon/pointmaps.hpp"
#include "skyreg/recon/reference.hpp"
#include "skyreg/train/data.hpp"
#include "train/train_fixture.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {

// One small urban and one small suburban benchmark, made once for the whole suite.
const std::string& synth_folder(const std::string& preset) {
  return test::small_synth("train_data", preset, preset, 2, 2, 5);
}

}  // namespace

TEST(TrainData, ListsManifestPairsBySplit) {
  const std::string d = synth_folder("urban");
  EXPECT_EQ(train::list_pairs(d, "all").size(), 4u);
  EXPECT_EQ(train::list_pairs(d, "urban").size(), 4u);
  const auto test = train::list_pairs(d, "test"), tr = train::list_pairs(d, "train");
  EXPECT_EQ(test.size() + tr.size(), 4u);
  for (const auto& p : tr) {
    EXPECT_TRUE(fs::exists(p.query_image));
    EXPECT_TRUE(fs::exists(p.reference));
    EXPECT_TRUE(p.reference_npz.empty());  // a tile
  }
  const auto sub = train::list_pairs(synth_folder("suburban"), "all");
  ASSERT_EQ(sub.size(), 4u);
  EXPECT_FALSE(sub[0].reference_npz.empty());
  EXPECT_TRUE(fs::exists(sub[0].reference));
  EXPECT_NE(test::error_of([] { train::list_pairs("/nonexistent/skyreg", "train"); }).find("no such data folder"),
            std::string::npos);
}

// The query's points, taken back from the reference frame to ECEF, project onto their own pixels
// with the query camera; the tile's points are an orthographic image (x, y affine in u, v).
TEST(TrainData, GroundTruthIsInTheReferenceFrame) {
  const std::string d = synth_folder("urban");
  const auto pairs = train::list_pairs(d, "all");
  train::PairLoader loader(geo::EarthModel::sphere(), 4096);  // full resolution
  const train::LoadedPair p = loader.load(pairs[0]);
  const recon::GeoReference ref = recon::load_tile_reference(
      pairs[0].reference, (fs::path(pairs[0].reference).parent_path() / "dsm.tif").string(), geo::EarthModel::sphere());
  const recon::ReferenceFrame f = recon::reference_frame(ref);
  const io::EvalNpz e = io::read_eval_npz(pairs[0].query_npz);
  const camera::PinholeCamera cam = e.camera();
  ASSERT_EQ(p.query_bgr.cols, 128);
  ASSERT_EQ(p.query_pts.size(), size_t(128 * 96));
  double worst = 0;
  size_t n = 0;
  for (int v = 0; v < 96; v += 3)
    for (int u = 0; u < 128; u += 3) {
      const Eigen::Vector3f& X = p.query_pts[size_t(v) * 128 + u];
      if (!X.allFinite()) continue;
      const Eigen::Vector3d ecef = f.R * X.cast<double>() + f.o;
      const auto px = cam.project(ecef);
      ASSERT_TRUE(px.has_value());
      worst = std::max(worst, (*px - Eigen::Vector2d(u, v)).norm());
      ++n;
    }
  EXPECT_GT(n, 1000u);
  EXPECT_LT(worst, 0.05);  // float32 points 1 km from the origin: ~0.1 mm
  // Tile: an affine fit of (x, y) on (u, v) leaves under 1% of a pixel.
  Eigen::MatrixXd A(0, 3);
  std::vector<Eigen::Vector2d> xy;
  std::vector<Eigen::Vector3d> rows;
  for (int v = 0; v < p.ref_bgr.rows; v += 4)
    for (int u = 0; u < p.ref_bgr.cols; u += 4) {
      const Eigen::Vector3f& X = p.ref_pts[size_t(v) * p.ref_bgr.cols + u];
      if (!X.allFinite()) continue;
      rows.emplace_back(u, v, 1);
      xy.emplace_back(X.x(), X.y());
      EXPECT_GT(X.z(), 500);  // z down from a frame 1000 m above the centre
    }
  A.resize(Eigen::Index(rows.size()), 3);
  Eigen::MatrixXd B(Eigen::Index(rows.size()), 2);
  for (size_t i = 0; i < rows.size(); ++i) A.row(Eigen::Index(i)) = rows[i], B.row(Eigen::Index(i)) = xy[i];
  const Eigen::MatrixXd sol = A.colPivHouseholderQr().solve(B);
  const double gsd = std::abs(sol(0, 0));
  EXPECT_NEAR(gsd, 500.0 / 128, 0.3);  // the urban tile spans about 500 m
  EXPECT_LT((A * sol - B).cwiseAbs().maxCoeff(), 0.05 * gsd);
  EXPECT_GT(sol(1, 1), 0);  // y south: grows down the rows
}

TEST(TrainData, SamplesAreDeterministicAndGeometryPreserving) {
  const std::string d = synth_folder("urban");
  const auto pairs = train::list_pairs(d, "all");
  train::PairLoader loader(geo::EarthModel::sphere(), 128);
  const train::LoadedPair p = loader.load(pairs[1]);
  train::SampleOptions o;
  o.long_side = 64;
  const train::Sample a = train::make_sample(p, o, 42), b = train::make_sample(p, o, 42), c = train::make_sample(p, o, 43);
  EXPECT_EQ(a.qw, 64);
  EXPECT_EQ(a.qh, 48);
  EXPECT_EQ(a.rw, 64);
  EXPECT_EQ(a.rh, 64);
  EXPECT_EQ(a.query_rgb, b.query_rgb);
  EXPECT_EQ(a.query_pts, b.query_pts);
  EXPECT_NE(a.query_rgb, c.query_rgb);
  for (float x : a.query_rgb) ASSERT_TRUE(x >= -1 && x <= 1);
  // Every sampled point is one of the loaded points (a crop selects pixels; it never moves points).
  size_t checked = 0;
  for (size_t i = 0; i < a.query_valid.size(); i += 7) {
    if (!a.query_valid[i]) continue;
    const Eigen::Vector3f s(a.query_pts[3 * i], a.query_pts[3 * i + 1], a.query_pts[3 * i + 2]);
    bool found = false;
    for (const auto& q : p.query_pts) found = found || (q.allFinite() && (q - s).norm() < 1e-4f);
    EXPECT_TRUE(found);
    ++checked;
  }
  EXPECT_GT(checked, 100u);
  // Without crops and jitter the network image is the working image resized.
  o.crop_min = 1;
  o.jitter = 0;
  const train::Sample full = train::make_sample(p, o, 1);
  const cv::Vec3b px = p.query_bgr.at<cv::Vec3b>(0, 0);
  EXPECT_NEAR((full.query_rgb[0] + 1) / 2 * 255, (px[2] + p.query_bgr.at<cv::Vec3b>(1, 1)[2]) / 2.0, 40);
}

TEST(TrainData, UnreadableSampleNamesTheFile) {
  const std::string d = synth_folder("urban");
  auto pairs = train::list_pairs(d, "all");
  const std::string bad = test::temp_path("train_data", "truncated.npz");
  {
    std::ifstream in(pairs[0].query_npz, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), {});
    std::ofstream(bad, std::ios::binary) << bytes.substr(0, bytes.size() / 3);
  }
  pairs[0].query_npz = bad;
  train::PairLoader loader(geo::EarthModel::sphere(), 128);
  const std::string err = test::error_of([&] { loader.load(pairs[0]); });
  EXPECT_NE(err.find("truncated.npz"), std::string::npos) << err;
}
