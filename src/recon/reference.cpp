#include "skyreg/recon/reference.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "skyreg/core/error.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/io/image.hpp"

namespace skyreg::recon {

namespace {
// The 2x2 cell around a fractional pixel and its bilinear weights; false off the image or where a
// corner is unknown.
struct Cell {
  int u0, v0, u1, v1;
  double w00, w01, w10, w11;
};
bool cell_at(const Raster<uint8_t>& valid, double u, double v, Cell& c) {
  const int W = valid.cols, H = valid.rows;
  if (!(u >= 0 && v >= 0 && u <= W - 1 && v <= H - 1)) return false;
  c.u0 = std::max(0, std::min(int(u), W - 2));
  c.v0 = std::max(0, std::min(int(v), H - 2));
  c.u1 = std::min(c.u0 + 1, W - 1);
  c.v1 = std::min(c.v0 + 1, H - 1);
  if (!valid(c.v0, c.u0) || !valid(c.v0, c.u1) || !valid(c.v1, c.u0) || !valid(c.v1, c.u1)) return false;
  const double a = u - c.u0, b = v - c.v0;
  c.w00 = (1 - a) * (1 - b);
  c.w01 = a * (1 - b);
  c.w10 = (1 - a) * b;
  c.w11 = a * b;
  return true;
}

}  // namespace

std::optional<Eigen::Vector3d> GeoReference::ecef_at(double u, double v) const {
  Cell c;
  if (!cell_at(valid, u, v, c)) return std::nullopt;
  return c.w00 * ecef(c.v0, c.u0) + c.w01 * ecef(c.v0, c.u1) + c.w10 * ecef(c.v1, c.u0) + c.w11 * ecef(c.v1, c.u1);
}

void GeoReference::update_geodetic() {
  geodetic = io::LatLonMap::unknown(width(), height());
  for (size_t i = 0; i < ecef.size(); ++i) {
    if (!valid.data[i]) continue;
    const geo::Geodetic g = earth.to_geodetic(ecef.data[i]);
    geodetic.lat.data[i] = g.lat_deg;
    geodetic.lon.data[i] = g.lon_deg;
    geodetic.alt.data[i] = g.alt_m;
    geodetic.valid.data[i] = 1;
  }
}

bool GeoReference::geodetic_at(double u, double v, double& lat, double& lon, double& alt) const {
  Cell c;
  if (geodetic.lat.empty() || !cell_at(valid, u, v, c)) return false;
  const int u0 = c.u0, v0 = c.v0, u1 = c.u1, v1 = c.v1;
  const double w00 = c.w00, w01 = c.w01, w10 = c.w10, w11 = c.w11;
  const auto& L = geodetic.lat;
  const auto& O = geodetic.lon;
  const auto& H = geodetic.alt;
  lat = w00 * L(v0, u0) + w01 * L(v0, u1) + w10 * L(v1, u0) + w11 * L(v1, u1);
  alt = w00 * H(v0, u0) + w01 * H(v0, u1) + w10 * H(v1, u0) + w11 * H(v1, u1);
  const double o0 = O(v0, u0);
  auto near = [o0](double o) { return o - o0 > 180 ? o - 360 : (o - o0 < -180 ? o + 360 : o); };
  lon = w00 * o0 + w01 * near(O(v0, u1)) + w10 * near(O(v1, u0)) + w11 * near(O(v1, u1));
  if (lon >= 180) lon -= 360;
  if (lon < -180) lon += 360;
  return true;
}

std::optional<Eigen::Vector2d> GeoReference::tile_pixel(double lat, double lon) const {
  if (!grid) return std::nullopt;
  double u = 0, v = 0;
  tile_pixels(1, &lat, &lon, &u, &v);
  if (!std::isfinite(u)) return std::nullopt;
  return Eigen::Vector2d(u, v);
}

void GeoReference::tile_pixels(size_t n, const double* lat, const double* lon, double* u, double* v) const {
  if (!grid) fail("tile_pixels: the reference is not an orthographic tile");
  for (size_t i = 0; i < n; ++i) {
    u[i] = lon[i];
    v[i] = lat[i];
  }
  if (grid_to_lonlat) grid_to_lonlat->inverse(n, u, v, nullptr);
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(u[i]) || !std::isfinite(v[i])) {
      u[i] = v[i] = std::nan("");
      continue;
    }
    const cv::Point2d p = grid->crs_to_pixel_center(u[i], v[i]);
    u[i] = p.x;
    v[i] = p.y;
  }
}

namespace {
// Depths that are not metres along the optical axis put the points where no ground is: millimetres
// tens of km under the surface, a nodata sentinel (65535, 1e10) far off, inverse depth at the camera.
// Refused, rather than lat/lon of places that are not there.
void check_depth_is_metres(const GeoReference& r, const io::FrameNpz& f, const std::string& path) {
  std::vector<double> depths;
  size_t off_earth = 0, valid = 0;
  double worst = 0;
  for (size_t i = 0; i < r.valid.size(); ++i) {
    if (!r.valid.data[i]) continue;
    ++valid;
    depths.push_back(f.depth.data[i]);
    const double a = r.geodetic.alt.data[i];
    if (!(a > -1000 && a < 10000)) {  // the Dead Sea shore to above Everest, with room
      ++off_earth;
      if (!(std::abs(a) <= std::abs(worst))) worst = a;
    }
  }
  if (valid == 0) return;
  std::nth_element(depths.begin(), depths.begin() + long(depths.size() / 2), depths.end());
  const double median = depths[depths.size() / 2];
  if (median < 1)
    fail(path, "its median depth is " + std::to_string(median) + " m: depth is metres along the optical axis, "
               "not inverse depth or another unit");
  if (off_earth > valid / 100)
    fail(path, std::to_string(off_earth) + " of " + std::to_string(valid) + " pixels' depths put their points up to " +
                   std::to_string(int(std::lround(std::abs(worst) / 1000))) + " km " + (worst < 0 ? "below" : "above") +
                   " the Earth's surface: depth is metres along the optical axis (millimetres? a nodata value? "
                   "give those pixels 0 or NaN)");
}
}  // namespace

GeoReference load_frame_reference(const std::string& image, const std::string& frame_npz,
                                  const geo::EarthModel& earth) {
  const io::FrameNpz f = io::read_frame_npz(frame_npz);
  GeoReference r;
  r.earth = earth;
  cv::Mat opaque;
  r.bgr = io::read_image_bgr(image, &opaque);
  if (r.bgr.cols != f.width() || r.bgr.rows != f.height())
    fail(image, "image is " + std::to_string(r.bgr.cols) + "x" + std::to_string(r.bgr.rows) + " but " + frame_npz +
                    " describes " + std::to_string(f.width()) + "x" + std::to_string(f.height()));
  io::check_frame_earth(f, frame_npz, earth);
  const camera::PinholeCamera cam = f.camera();
  if (const std::string p = cam.problem(); !p.empty()) fail(frame_npz, p);
  // A view of the ground looks down: an axis above the horizon is a camera read in another
  // convention (radians for degrees, OpenGL axes, world-to-camera).
  const Eigen::Vector3d up = cam.center().normalized(), axis = cam.rotation().col(2);
  if (const double elevation = std::asin(std::clamp(axis.dot(up), -1.0, 1.0)) * 180 / M_PI; elevation > 0)
    fail(frame_npz, "its camera looks " + std::to_string(int(std::lround(elevation))) +
                        " deg above the horizon, which no view of the ground does (rot_euler_xyz_deg is in degrees, "
                        "camera-to-world, OpenCV axes: x right, y down, z forward)");
  r.ecef = Raster<Eigen::Vector3d>(f.height(), f.width(), Eigen::Vector3d::Constant(std::nan("")));
  r.valid = Raster<uint8_t>(f.height(), f.width(), 0);
  for (int v = 0; v < f.height(); ++v)
    for (int u = 0; u < f.width(); ++u) {
      const double z = f.depth(v, u);
      bool ok = std::isfinite(z) && z > 0;
      if (ok && !opaque.empty() && !opaque.at<uint8_t>(v, u)) {  // a depth where the image shows nothing
        ok = false;
        ++r.transparent_pixels;
      }
      r.valid(v, u) = ok;
      if (ok) r.ecef(v, u) = cam.unproject(u, v, z);
      else r.ecef(v, u).setConstant(std::nan(""));
    }
  r.camera = cam;
  r.surface.kind = "depth";
  r.surface.path = frame_npz;
  r.update_geodetic();
  check_depth_is_metres(r, f, frame_npz);
  return r;
}

}  // namespace skyreg::recon
