// The reference draped on its own surface: rays through the true query camera must find the
// points the query saw, and the rendering from that camera must look like the query (and much less
// so from a camera 20 m away), which is what pnp-dem's rendering checks rely on.
#include <gtest/gtest.h>

#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "skyreg/geo/distance.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/match/reference_surface.hpp"
#include "skyreg/synth/generator.hpp"
#include "test_util.hpp"

using namespace skyreg;
namespace fs = std::filesystem;

namespace {
struct Scene {
  std::string dir;
  recon::GeoReference ref;
  geo::EnuFrame frame;
  io::EvalNpz gt;
  cv::Mat query;
  static std::string make() {
    synth::SynthOptions o;
    o.preset = "urban";
    o.views = 1;
    o.seed = 3;
    o.width = 256;
    o.height = 192;
    o.progress = false;
    o.out = test::temp_path("surface", "urban3");
    if (!fs::exists(o.out + "/manifest.json")) synth::run_synth(o);
    return o.out;
  }
  Scene()
      : dir(make()),
        ref(recon::load_tile_reference(dir + "/scene_000/reference/tile.tif", dir + "/scene_000/reference/dsm.tif",
                                       geo::EarthModel::sphere())),
        frame({ref.geodetic.lat(ref.height() / 2, ref.width() / 2), ref.geodetic.lon(ref.height() / 2, ref.width() / 2), 0},
              geo::EarthModel::sphere()),
        gt(io::read_eval_npz(dir + "/scene_000/queries/query_000.npz")),
        query(io::read_image_bgr(dir + "/scene_000/queries/query_000.png")) {}

  match::LocalCamera camera(const Eigen::Vector3d& offset_enu = Eigen::Vector3d::Zero()) const {
    match::LocalCamera c;
    c.K = gt.K;
    c.cam_to_local = frame.enu_to_ecef_rotation().transpose() * gt.cam2world.topLeftCorner<3, 3>();
    c.centre = frame.ecef_to_enu(gt.cam2world.topRightCorner<3, 1>()) + offset_enu;
    c.width = query.cols;
    c.height = query.rows;
    return c;
  }
};

// Normalised cross-correlation of two grey images where `mask` is set.
double ncc(const cv::Mat& a_bgr, const cv::Mat& b_bgr, const cv::Mat& mask) {
  cv::Mat a, b;
  cv::cvtColor(a_bgr, a, cv::COLOR_BGR2GRAY);
  cv::cvtColor(b_bgr, b, cv::COLOR_BGR2GRAY);
  a.convertTo(a, CV_64F);
  b.convertTo(b, CV_64F);
  cv::Scalar ma, sa, mb, sb;
  cv::meanStdDev(a, ma, sa, mask);
  cv::meanStdDev(b, mb, sb, mask);
  cv::Mat prod = (a - ma[0]).mul(b - mb[0]);
  return cv::mean(prod, mask)[0] / (sa[0] * sb[0]);
}
}  // namespace

TEST(ReferenceSurface, RaysThroughTheTrueCameraFindTheQuerysGroundTruth) {
  const Scene s;
  const match::ReferenceSurface surface(s.ref, s.frame);
  const match::LocalCamera cam = s.camera();
  std::vector<double> err;
  int missed = 0;
  for (int v = 0; v < s.query.rows; v += 4)
    for (int u = 0; u < s.query.cols; u += 4) {
      if (!s.gt.gps.valid(v, u)) continue;
      const auto X = surface.point_at(cam, u, v);
      if (!X) {
        ++missed;
        continue;
      }
      const geo::Geodetic g = s.ref.earth.to_geodetic(s.frame.enu_to_ecef(*X));
      err.push_back(geo::haversine_m(g.lat_deg, g.lon_deg, s.gt.gps.lat(v, u), s.gt.gps.lon(v, u)));
    }
  ASSERT_GT(err.size(), 2000u);
  std::nth_element(err.begin(), err.begin() + long(err.size() / 2), err.end());
  // The surface is the 1 m DSM: ground and roofs land within a fraction of a metre, walls (seen in
  // the query, a vertical step in the DSM) within a cell or two.
  EXPECT_LT(err[err.size() / 2], 0.5);
  EXPECT_LT(missed, int(err.size() / 20));  // rays leaving the tile's extent near the horizon
}

TEST(ReferenceSurface, TheRenderingFromTheTrueCameraLooksLikeTheQuery) {
  const Scene s;
  const match::ReferenceSurface surface(s.ref, s.frame);
  const match::SurfaceView right = surface.render(s.camera());
  const match::SurfaceView off = surface.render(s.camera({20, 0, 0}));
  ASSERT_EQ(right.bgr.size(), s.query.size());
  EXPECT_GT(cv::countNonZero(right.mask), s.query.rows * s.query.cols * 9 / 10);
  const double ncc_right = ncc(right.bgr, s.query, right.mask), ncc_off = ncc(off.bgr, s.query, off.mask);
  std::printf("NCC with the query: true camera %.3f, 20 m east %.3f\n", ncc_right, ncc_off);
  // Not near 1: the two captures have other light (shadows fall elsewhere) and other vehicles, and
  // the tile has no facades, so walls show the roof edge's colour stretched down (measured 0.37).
  EXPECT_GT(ncc_right, 0.3);
  EXPECT_LT(ncc_off, ncc_right - 0.2);
}

// reference_px_per_pixel (what decides RenderMatcher's half-size matching): a nadir camera 150 m
// over the tile spans (150 m - heights) / focal metres per pixel, the tile's pixel size apart;
// twice the focal, half the span.
TEST(ReferenceSurface, ItSaysHowManyReferencePixelsOnePixelOfACameraSpans) {
  const Scene s;
  const match::ReferenceSurface surface(s.ref, s.frame);
  const int cu = s.ref.width() / 2, cv_ = s.ref.height() / 2;
  const double tile_px_m = (*s.ref.ecef_at(cu + 1, cv_) - *s.ref.ecef_at(cu, cv_)).norm();
  const double ground = s.frame.ecef_to_enu(*s.ref.ecef_at(cu, cv_)).z();
  const auto nadir = [&](double focal) {
    match::LocalCamera c;
    c.K << focal, 0, 127.5, 0, focal, 95.5, 0, 0, 1;
    c.cam_to_local.col(0) = Eigen::Vector3d::UnitX();
    c.cam_to_local.col(1) = -Eigen::Vector3d::UnitY();
    c.cam_to_local.col(2) = -Eigen::Vector3d::UnitZ();
    c.centre = s.frame.ecef_to_enu(*s.ref.ecef_at(cu, cv_)) + Eigen::Vector3d(0, 0, 150);
    c.width = 256;
    c.height = 192;
    return c;
  };
  const double wide = surface.reference_px_per_pixel(nadir(200)), narrow = surface.reference_px_per_pixel(nadir(400));
  const double expected = 150.0 / 200.0 / tile_px_m;  // over ground at the centre's height
  std::printf("tile pixel %.3f m (surface at the centre: %.1f m up); reference px per px: f 200 %.3f (flat ground: %.3f), f 400 %.3f\n",
              tile_px_m, ground, wide, expected, narrow);
  EXPECT_NEAR(wide, expected, 0.25 * expected);  // roofs are nearer than the ground
  EXPECT_NEAR(narrow / wide, 0.5, 0.03);
}
