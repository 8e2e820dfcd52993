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

// An 8-bit image of the tile's bands for matching and display. 8-bit bands are used as they are;
// deeper ones (16-bit or float imagery, common for satellite products) get the stretch QGIS shows
// them with by default: their 2nd-98th percentile over all bands (nodata and non-finite values left
// out) mapped linearly onto 0-255, so that colours keep their balance; nodata and non-finite pixels
// become 0. A plain convertTo would saturate 16-bit data to white. The percentiles come from at most
// ~1M samples and each band is converted as stored, so a large tile costs a byte per pixel more.
cv::Mat to_8bit(const std::vector<cv::Mat>& bgr_bands, const std::optional<double>& nodata, const std::string& path) {
  cv::Mat out;
  if (bgr_bands.front().depth() == CV_8U) {
    cv::merge(bgr_bands, out);
    return out;
  }
  const size_t pixels = bgr_bands.front().total(), stride = std::max<size_t>(1, 3 * pixels / 1000000);
  const auto usable = [&](double x) { return std::isfinite(x) && !(nodata && x == *nodata); };
  std::vector<double> sample;
  for (const cv::Mat& band : bgr_bands) {
    for (size_t i = 0; i < pixels; i += stride) {
      const int r = int(i / size_t(band.cols)), c = int(i % size_t(band.cols));
      double x = 0;
      switch (band.depth()) {
        case CV_16U: x = band.at<uint16_t>(r, c); break;
        case CV_16S: x = band.at<int16_t>(r, c); break;
        case CV_32S: x = band.at<int32_t>(r, c); break;
        case CV_32F: x = band.at<float>(r, c); break;
        case CV_64F: x = band.at<double>(r, c); break;
        default: fail(path, "unsupported pixel type for an image band");
      }
      if (usable(x)) sample.push_back(x);
    }
  }
  if (sample.empty()) fail(path, "the tile has no finite pixel value");
  const auto at = [&](double q) {
    const size_t k = std::min(sample.size() - 1, size_t(q * double(sample.size() - 1)));
    std::nth_element(sample.begin(), sample.begin() + long(k), sample.end());
    return sample[k];
  };
  const double lo = at(0.02), hi = at(0.98);
  const double scale = hi > lo ? 255.0 / (hi - lo) : 0.0;
  std::vector<cv::Mat> eight(bgr_bands.size());
  for (size_t k = 0; k < bgr_bands.size(); ++k) {
    const cv::Mat& band = bgr_bands[k];
    band.convertTo(eight[k], CV_8U, scale, -lo * scale);  // saturating
    if (band.depth() == CV_32F || band.depth() == CV_64F || nodata) {
      cv::Mat bad = band != band;  // NaN
      if (nodata) bad |= band == *nodata;
      if (band.depth() == CV_32F || band.depth() == CV_64F) {
        cv::Mat inf = cv::abs(band) == std::numeric_limits<double>::infinity();
        bad |= inf;
      }
      eight[k].setTo(0, bad);
    }
  }
  cv::merge(eight, out);
  return out;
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
  const cv::Point2d p = grid->crs_to_pixel_center(lon, lat);
  return Eigen::Vector2d(p.x, p.y);
}

GeoReference load_tile_reference(const std::string& tile_tif, const std::string& dem_tif,
                                 const geo::EarthModel& earth) {
  io::GeoRaster tile = io::read_georeferenced(tile_tif);
  const io::GeoRaster dem = io::read_georeferenced(dem_tif);
  if (dem.width != tile.width || dem.height != tile.height)
    fail(dem_tif, "surface model is " + std::to_string(dem.width) + "x" + std::to_string(dem.height) +
                      " but the tile is " + std::to_string(tile.width) + "x" + std::to_string(tile.height) +
                      " (they must share one grid)");
  for (int i = 0; i < 6; ++i)
    if (std::abs(dem.geotransform[i] - tile.geotransform[i]) > 1e-9 * (1 + std::abs(tile.geotransform[i])))
      fail(dem_tif, "surface model and tile have different geotransforms (they must share one grid)");
  const geo::CrsTransform to_geo(tile.crs_wkt);
  if (to_geo.source_linear_unit_m() != 0.0)
    fail(tile_tif, "the tile's grid must be geographic (lat/lon); reproject it, e.g. gdalwarp -t_srs EPSG:4326");
  GeoReference r;
  r.earth = earth;
  r.bgr = tile.bands.size() >= 3 ? to_8bit({tile.bands[2], tile.bands[1], tile.bands[0]}, tile.nodata, tile_tif)
                                 : to_8bit({tile.bands[0], tile.bands[0], tile.bands[0]}, tile.nodata, tile_tif);
  r.ecef = Raster<Eigen::Vector3d>(tile.height, tile.width, Eigen::Vector3d::Constant(std::nan("")));
  r.valid = Raster<uint8_t>(tile.height, tile.width, 0);
  cv::Mat alt;
  dem.bands[0].convertTo(alt, CV_64F);
  for (int v = 0; v < tile.height; ++v)
    for (int u = 0; u < tile.width; ++u) {
      const cv::Point2d ll = tile.pixel_center_to_crs(u, v);  // EPSG:4326 in GIS order: lon, lat
      const double h = alt.at<double>(v, u);
      const bool ok = std::isfinite(h) && !(dem.nodata && h == *dem.nodata);
      r.valid(v, u) = ok;
      if (ok) r.ecef(v, u) = earth.to_ecef({ll.y, ll.x, h});
      else r.ecef(v, u).setConstant(std::nan(""));
    }
  r.grid = std::move(tile);
  r.grid->bands.clear();  // keep the grid, not a second copy of the pixels
  r.update_geodetic();
  return r;
}

GeoReference load_frame_reference(const std::string& image, const std::string& frame_npz,
                                  const geo::EarthModel& earth) {
  const io::FrameNpz f = io::read_frame_npz(frame_npz);
  GeoReference r;
  r.earth = earth;
  r.bgr = io::read_image_bgr(image);
  if (r.bgr.cols != f.width() || r.bgr.rows != f.height())
    fail(image, "image is " + std::to_string(r.bgr.cols) + "x" + std::to_string(r.bgr.rows) + " but " + frame_npz +
                    " describes " + std::to_string(f.width()) + "x" + std::to_string(f.height()));
  const camera::PinholeCamera cam = f.camera();
  if (const std::string p = cam.problem(); !p.empty()) fail(frame_npz, p);
  r.ecef = Raster<Eigen::Vector3d>(f.height(), f.width(), Eigen::Vector3d::Constant(std::nan("")));
  r.valid = Raster<uint8_t>(f.height(), f.width(), 0);
  for (int v = 0; v < f.height(); ++v)
    for (int u = 0; u < f.width(); ++u) {
      const double z = f.depth(v, u);
      const bool ok = std::isfinite(z) && z > 0;
      r.valid(v, u) = ok;
      if (ok) r.ecef(v, u) = cam.unproject(u, v, z);
      else r.ecef(v, u).setConstant(std::nan(""));
    }
  r.camera = cam;
  r.update_geodetic();
  return r;
}

}  // namespace skyreg::recon
