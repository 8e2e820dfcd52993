// The photo drawn on a grid (mosaic.tif, overlay.png) and the footprint (footprint.geojson), on maps
// whose answer is known.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include "skyreg/io/polygons.hpp"
#include "skyreg/pipeline/outputs.hpp"

using namespace skyreg;

namespace {
cv::Mat texture(int w, int h, unsigned seed) {
  cv::Mat noise(h / 4 + 1, w / 4 + 1, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::Mat img;
  cv::resize(noise, img, cv::Size(w, h), 0, 0, cv::INTER_CUBIC);  // smooth, so bilinear sampling is meaningful
  return img;
}

io::LatLonMap all_valid(int w, int h) {
  io::LatLonMap m = io::LatLonMap::unknown(w, h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      m.lat(v, u) = 40.0 - v * 1e-5;
      m.lon(v, u) = -80.0 + u * 1e-5;
      m.valid(v, u) = 1;
    }
  return m;
}

cv::Vec3d bilinear(const cv::Mat& img, double x, double y) {
  const int x0 = int(std::floor(x)), y0 = int(std::floor(y));
  const double fx = x - x0, fy = y - y0;
  cv::Vec3d out(0, 0, 0);
  for (int dy = 0; dy <= 1; ++dy)
    for (int dx = 0; dx <= 1; ++dx) {
      const cv::Vec3b p = img.at<cv::Vec3b>(std::min(y0 + dy, img.rows - 1), std::min(x0 + dx, img.cols - 1));
      out += cv::Vec3d(p) * ((dx ? fx : 1 - fx) * (dy ? fy : 1 - fy));
    }
  return out;
}
}  // namespace

// A grid 1.7x finer than the photo, turned by 20 degrees: every grid pixel inside the photo's image is
// drawn (a splat of one grid pixel per photo pixel would leave two in three empty), each with the
// photo's colour at the place the inverse map gives.
TEST(WarpOntoGrid, AnAffineMapLeavesNoHolesAndSamplesThePhotoBack) {
  const int w = 64, h = 48, W = 200, H = 180;
  const cv::Mat q = texture(w, h, 7);
  const io::LatLonMap m = all_valid(w, h);
  const double s = 1.7, a = 20 * M_PI / 180, ox = 60, oy = 10;
  std::vector<double> gx(size_t(w * h)), gy(gx.size());
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      gx[size_t(v * w + u)] = ox + s * (std::cos(a) * u - std::sin(a) * v);
      gy[size_t(v * w + u)] = oy + s * (std::sin(a) * u + std::cos(a) * v);
    }
  const pipeline::GridImage g = pipeline::warp_onto_grid(q, m, gx, gy, {}, W, H);
  int inside = 0, drawn = 0, outside_drawn = 0;
  double worst = 0, sum = 0;
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const double dx = (x - ox) / s, dy = (y - oy) / s;
      const double u = std::cos(a) * dx + std::sin(a) * dy, v = -std::sin(a) * dx + std::cos(a) * dy;
      const bool in = u >= 0.01 && v >= 0.01 && u <= w - 1.01 && v <= h - 1.01;
      const bool covered = g.covered.at<uint8_t>(y, x) != 0;
      if (!in) {
        if (covered && (u < -0.01 || v < -0.01 || u > w - 0.99 || v > h - 0.99)) ++outside_drawn;
        continue;
      }
      ++inside;
      if (!covered) continue;
      ++drawn;
      const cv::Vec3d want = bilinear(q, u, v);
      const cv::Vec3b got = g.bgr.at<cv::Vec3b>(y, x);
      for (int c = 0; c < 3; ++c) {
        worst = std::max(worst, std::abs(want[c] - got[c]));
        sum += std::abs(want[c] - got[c]);
      }
    }
  EXPECT_GT(inside, 5000);
  EXPECT_EQ(drawn, inside);
  EXPECT_EQ(outside_drawn, 0);
  // OpenCV's remap places the sample to 1/32 px: within a few grey levels on this steep texture
  EXPECT_LE(worst, 3.0);
  EXPECT_LT(sum / (3.0 * drawn), 0.5);
}

// A photo far finer than the grid (a 12 Mpx photo on a small tile): each grid pixel falls in a
// block a fraction of a pixel wide, and is drawn all the same.
TEST(WarpOntoGrid, APhotoFinerThanTheGridCoversItToo) {
  const int w = 4000, h = 3000, W = 40, H = 30;
  const cv::Mat q = texture(w, h, 5);
  const io::LatLonMap m = all_valid(w, h);
  std::vector<double> gx(size_t(w * h)), gy(gx.size());
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      gx[size_t(v * w + u)] = 2 + 0.008 * u;
      gy[size_t(v * w + u)] = 2 + 0.008 * v;
    }
  const pipeline::GridImage g = pipeline::warp_onto_grid(q, m, gx, gy, {}, W, H);
  int drawn = 0;
  for (int y = 2; y <= 25; ++y)
    for (int x = 2; x <= 33; ++x) drawn += g.covered.at<uint8_t>(y, x) != 0;
  EXPECT_EQ(drawn, 24 * 32);
  EXPECT_EQ(g.covered.at<uint8_t>(0, 0), 0);
}

// An occlusion edge: the right half of the photo lands 40 px further right (the ground behind a
// building). The 40 px between the halves are not smeared with the pixels on either side.
TEST(WarpOntoGrid, AnOcclusionEdgeIsLeftOpen) {
  const int w = 60, h = 40;
  const cv::Mat q = texture(w, h, 3);
  const io::LatLonMap m = all_valid(w, h);
  std::vector<double> gx(size_t(w * h)), gy(gx.size());
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      gx[size_t(v * w + u)] = 5 + u + (u >= 30 ? 40 : 0);
      gy[size_t(v * w + u)] = 5 + v;
    }
  const pipeline::GridImage g = pipeline::warp_onto_grid(q, m, gx, gy, {}, 120, 50);
  for (int y = 6; y < 44; ++y) {
    EXPECT_EQ(g.covered.at<uint8_t>(y, 20), 255) << y;  // the left half
    EXPECT_EQ(g.covered.at<uint8_t>(y, 90), 255) << y;  // the right half
    for (int x = 36; x <= 73; ++x) ASSERT_EQ(g.covered.at<uint8_t>(y, x), 0) << x << "," << y;
  }
}

// Two sheets over the same ground: the higher one is what the mosaic shows, as from above.
TEST(WarpOntoGrid, WhereSheetsOverlapTheHigherPointWins) {
  const int w = 40, h = 20;
  // The left half (blue) is the higher one and drawn first, so "the last drawn wins" would show red.
  cv::Mat q(h, w, CV_8UC3, cv::Scalar(200, 0, 0));
  q.colRange(20, 40).setTo(cv::Scalar(0, 0, 200));
  io::LatLonMap m = all_valid(w, h);
  std::vector<double> gx(size_t(w * h)), gy(gx.size());
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      // columns 0-19 and 20-39 land on the same 20 grid columns; the left half is 10 m higher
      gx[size_t(v * w + u)] = 2 + (u % 20) * 1.0;
      gy[size_t(v * w + u)] = 2 + v;
      m.alt(v, u) = u < 20 ? 110 : 100;
    }
  const std::vector<double> height(m.alt.ptr(), m.alt.ptr() + m.alt.size());
  const pipeline::GridImage g = pipeline::warp_onto_grid(q, m, gx, gy, height, 30, 30);
  const cv::Vec3b p = g.bgr.at<cv::Vec3b>(10, 10);
  EXPECT_EQ(g.covered.at<uint8_t>(10, 10), 255);
  EXPECT_GT(p[0], 150) << p;  // blue: the left half, 10 m higher
  EXPECT_LT(p[2], 50) << p;
  // Without ranks the last drawn shows (red): the order alone did not make it blue above.
  EXPECT_GT(pipeline::warp_onto_grid(q, m, gx, gy, {}, 30, 30).bgr.at<cv::Vec3b>(10, 10)[2], 150);
  // Ranked the other way (nearness to an oblique camera that sees the lower sheet first), red wins.
  std::vector<double> nearness(height.size());
  for (size_t i = 0; i < height.size(); ++i) nearness[i] = -height[i];
  EXPECT_GT(pipeline::warp_onto_grid(q, m, gx, gy, nearness, 30, 30).bgr.at<cv::Vec3b>(10, 10)[2], 150);
}

// A perspective reference: two points on one ray of its camera land on the same reference pixel, and
// the one its camera sees is the nearer. The camera looks up a slope here, so the nearer point is the
// lower one: ranking by height (right for a map seen from above) would pick the hidden one.
TEST(PlaceOnReference, APerspectiveViewRanksByNearnessToItsCamera) {
  recon::GeoReference ref;
  ref.earth = geo::EarthModel::sphere();
  const double lat = 46.0, lon = 7.0;
  const Eigen::Vector3d ground = ref.earth.to_ecef({lat, lon, 500});
  const Eigen::Vector3d up = ground.normalized();
  const Eigen::Vector3d east = Eigen::Vector3d::UnitZ().cross(up).normalized();
  const Eigen::Vector3d north = up.cross(east);
  // The camera 300 m south and 200 m BELOW the ground point (a slope below), looking north and up at it.
  const Eigen::Vector3d centre = ground - 300 * north - 200 * up;
  const Eigen::Vector3d z = (ground - centre).normalized(), x = east, y = z.cross(x);
  Eigen::Matrix3d R;
  R << x, y, z;
  ref.camera = camera::PinholeCamera::from_vertical_fov(100, 80, 60, R, centre);
  ref.ecef = Raster<Eigen::Vector3d>(80, 100, Eigen::Vector3d::Zero());
  // The ground point, and one 100 m further along the same ray (higher up the view, further away).
  const Eigen::Vector3d far = ground + 100 * z;
  io::LatLonMap m = io::LatLonMap::unknown(3, 1);
  for (int u = 0; u < 2; ++u) {
    const geo::Geodetic g = ref.earth.to_geodetic(u == 0 ? ground : far);
    m.lat(0, u) = g.lat_deg;
    m.lon(0, u) = g.lon_deg;
    m.alt(0, u) = g.alt_m;
    m.valid(0, u) = 1;
  }
  ASSERT_GT(m.alt(0, 1), m.alt(0, 0));  // the far point is the higher one
  const pipeline::ReferencePlacement on = pipeline::place_on_reference(ref, m);
  ASSERT_EQ(on.x.size(), 3u);
  EXPECT_NEAR(on.x[0], 50, 1e-6);  // on the optical axis: cx = W/2, the SkyReg frame convention
  EXPECT_NEAR(on.x[0], on.x[1], 1e-6);
  EXPECT_NEAR(on.y[0], on.y[1], 1e-6);
  EXPECT_NEAR(on.rank[0], -(ground - centre).norm(), 1e-3);
  EXPECT_GT(on.rank[0], on.rank[1]);  // nearer wins, though lower
  EXPECT_TRUE(std::isnan(on.x[2]) && std::isnan(on.rank[2]));  // not registered
}

namespace {
double ring_area_m2(const nlohmann::json& ring) {  // shoelace on a local plane, positive counter-clockwise
  const double R = 6371008.8 * M_PI / 180, c = std::cos(ring[0][1].get<double>() * M_PI / 180);
  double a = 0;
  for (size_t k = 0; k + 1 < ring.size(); ++k)
    a += ring[k][0].get<double>() * c * R * ring[k + 1][1].get<double>() * R -
         ring[k + 1][0].get<double>() * c * R * ring[k][1].get<double>() * R;
  return a / 2;
}
}  // namespace

// The footprint is the outline of the registered pixels, wherever they are: here a region that
// touches no image border (the old border walk found nothing), then two separate regions.
TEST(Footprint, OutlinesTheRegisteredPixelsCounterClockwise) {
  const int w = 100, h = 80;
  io::LatLonMap m = all_valid(w, h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) m.valid(v, u) = (u >= 20 && u < 70 && v >= 10 && v < 50) ? 1 : 0;
  auto fc = nlohmann::json::parse(pipeline::footprint_geojson(m, {{"method", "x"}}));
  const auto& g = fc["features"][0]["geometry"];
  ASSERT_EQ(g["type"], "Polygon") << g.dump();
  const auto& ring = g["coordinates"][0];
  EXPECT_EQ(ring.front(), ring.back());
  // Pixel centres 20..69 x 10..49: a 49 x 39 pixel rectangle of 1e-5 degree pixels.
  const double px_lat = 1e-5 * 6371008.8 * M_PI / 180, px_lon = px_lat * std::cos(40 * M_PI / 180);
  EXPECT_NEAR(ring_area_m2(ring), 49 * px_lon * 39 * px_lat, 0.02 * 49 * px_lon * 39 * px_lat);
  for (const auto& p : ring) {
    EXPECT_GE(p[0].get<double>(), -80.0 + 20e-5 - 1e-9);
    EXPECT_LE(p[0].get<double>(), -80.0 + 69e-5 + 1e-9);
  }
  EXPECT_EQ(fc["features"][0]["properties"]["method"], "x");

  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) m.valid(v, u) = ((u < 30 || u >= 60) && v >= 5 && v < 75) ? 1 : 0;
  m.valid(2, 45) = 1;  // a speck is left out
  fc = nlohmann::json::parse(pipeline::footprint_geojson(m, {}));
  const auto& mg = fc["features"][0]["geometry"];
  ASSERT_EQ(mg["type"], "MultiPolygon") << mg.dump();
  ASSERT_EQ(mg["coordinates"].size(), 2u);
  for (const auto& poly : mg["coordinates"]) EXPECT_GT(ring_area_m2(poly[0]), 0.0);

  m.valid = Raster<uint8_t>(h, w, 0);
  fc = nlohmann::json::parse(pipeline::footprint_geojson(m, {}));
  EXPECT_TRUE(fc["features"][0]["geometry"].is_null());
}

// An all-valid view whose top edge lands on the ground as a wave (relief along an oblique view's far
// edge): the outline follows the ground, within a pixel's ground size of every edge pixel, where
// an outline simplified in the image was the four corners (up to 22 m off on real views). And a
// map of one place (the centre method) is a Point, not a zero-area polygon.
TEST(Footprint, FollowsTheGroundAndAMapOfOnePlaceIsAPoint) {
  const int w = 400, h = 300;
  io::LatLonMap m = all_valid(w, h);
  const double step = 1e-5;  // degrees per pixel
  for (int u = 0; u < w; ++u)
    for (int v = 0; v < h; ++v) m.lat(v, u) += (1.0 - double(v) / h) * 30 * step * std::sin(u * 2 * M_PI / 100);
  const auto fc = nlohmann::json::parse(pipeline::footprint_geojson(m, {}));
  const auto& g = fc["features"][0]["geometry"];
  ASSERT_EQ(g["type"], "Polygon") << g.dump().substr(0, 200);
  const auto& ring = g["coordinates"][0];
  EXPECT_GT(ring.size(), 10u);
  // Every top-edge pixel within 2.5 pixels of the ring (distance to its segments, in degrees; the
  // simplification allows 1.5 ground spacings, which the wave stretches).
  double worst = 0;
  for (int u = 0; u < w; ++u) {
    const double x = m.lon(0, u), y = m.lat(0, u);
    double best = 1e9;
    for (size_t k = 0; k + 1 < ring.size(); ++k) {
      const double ax = ring[k][0], ay = ring[k][1], bx = ring[k + 1][0], by = ring[k + 1][1];
      const double t = std::clamp(((x - ax) * (bx - ax) + (y - ay) * (by - ay)) / ((bx - ax) * (bx - ax) + (by - ay) * (by - ay) + 1e-30), 0.0, 1.0);
      best = std::min(best, std::hypot(x - ax - t * (bx - ax), y - ay - t * (by - ay)));
    }
    worst = std::max(worst, best);
  }
  EXPECT_LT(worst, 2.5 * step) << worst / step << " pixels";
  io::LatLonMap one = all_valid(w, h);
  for (auto& x : one.lat.data) x = 40.0;
  for (auto& x : one.lon.data) x = -80.0;
  const auto p = nlohmann::json::parse(pipeline::footprint_geojson(one, {}))["features"][0]["geometry"];
  EXPECT_EQ(p["type"], "Point") << p.dump();
  EXPECT_EQ(p["coordinates"][0].get<double>(), -80.0);
}

// A ring that crosses itself (a bow tie: an oblique view's outline folded by relief) becomes the
// area it encloses, two triangles, oriented counter-clockwise; a valid ring comes back as it was.
TEST(Footprint, ASelfCrossingOutlineIsMadeValid) {
  const std::vector<io::Polygon> bow = io::valid_polygons({{{0, 0}, {1e-3, 1e-3}, {1e-3, 0}, {0, 1e-3}}});
  double area = 0;
  for (const auto& p : bow) {
    double a = 0;
    for (size_t k = 0; k < p.exterior.size(); ++k) {
      const auto& u = p.exterior[k];
      const auto& v = p.exterior[(k + 1) % p.exterior.size()];
      a += 0.5 * (u[0] * v[1] - v[0] * u[1]);
    }
    EXPECT_GT(a, 0);  // counter-clockwise
    area += a;
  }
  EXPECT_EQ(bow.size(), 2u);
  EXPECT_NEAR(area, 0.5e-6, 1e-12);
  const io::Ring square = {{0, 0}, {0, 1e-3}, {1e-3, 1e-3}, {1e-3, 0}};  // clockwise
  const std::vector<io::Polygon> same = io::valid_polygons({square});
  ASSERT_EQ(same.size(), 1u);
  EXPECT_EQ(same[0].exterior.size(), 4u);
  EXPECT_EQ(same[0].exterior[0][1], 0.0);  // reversed to counter-clockwise: (1e-3, 0) follows (0, 0)
  EXPECT_EQ(same[0].exterior[1][0], 1e-3);
}

// A view across the antimeridian: its outline keeps continuous longitudes (past 180) rather than
// vertices wrapped to -180, which would make a polygon around the globe.
TEST(Footprint, AViewAcrossTheAntimeridianStaysInPlace) {
  const int w = 100, h = 80;
  io::LatLonMap m = all_valid(w, h);
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      double lon = 179.9995 + u * 1e-5;
      m.lon(v, u) = lon > 180 ? lon - 360 : lon;
    }
  const auto g = nlohmann::json::parse(pipeline::footprint_geojson(m, {}))["features"][0]["geometry"];
  ASSERT_EQ(g["type"], "Polygon") << g.dump();
  double lo = 1e9, hi = -1e9;
  for (const auto& p : g["coordinates"][0]) {
    lo = std::min(lo, p[0].get<double>());
    hi = std::max(hi, p[0].get<double>());
  }
  EXPECT_LT(hi - lo, 0.01) << lo << " .. " << hi;
  EXPECT_NEAR(ring_area_m2(g["coordinates"][0]), 99 * 79 * std::pow(1e-5 * 6371008.8 * M_PI / 180, 2) * std::cos(40 * M_PI / 180),
              0.03 * 99 * 79 * 1.2);
}
