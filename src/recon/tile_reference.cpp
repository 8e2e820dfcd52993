#include "skyreg/recon/tile_reference.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <sstream>
#include <vector>

#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/io/geotiff.hpp"

namespace skyreg::recon {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string fixed(double x, int digits) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, x);
  return b;
}

// The nodata value as the band stores it: a Float32 band's -9999.9 is float(-9999.9), not the double.
double stored_nodata(double nodata, int depth) {
  if (depth == CV_32F) return double(float(nodata));
  return nodata;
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
  const double nd = nodata ? stored_nodata(*nodata, bgr_bands.front().depth()) : 0;
  const auto usable = [&](double x) { return std::isfinite(x) && !(nodata && x == nd); };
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
    if (band.depth() == CV_32F || band.depth() == CV_64F || nodata) eight[k].setTo(0, io::no_data(band, nodata));
  }
  cv::merge(eight, out);
  return out;
}

// WGS84 lon/lat of every pixel centre of `grid`. Through PROJ on a lattice every 8 pixels and
// bilinear in between when that is exact to 1e-9 degrees (0.1 mm) at every lattice cell's centre,
// which holds for any smooth projection over a tile; PROJ at every pixel otherwise (a grid across
// the antimeridian or a pole, say). PROJ costs ~1 us a point, seconds for a large window.
void grid_lonlat(const io::GeoRaster& grid, const geo::SharedCrsTransform* t, Raster<double>& lat,
                 Raster<double>& lon) {
  const int W = grid.width, H = grid.height;
  lat = Raster<double>(H, W, kNaN);
  lon = Raster<double>(H, W, kNaN);
  if (!t) {  // the grid is EPSG:4326 itself (GDAL's geotransform is lon, lat)
    for (int v = 0; v < H; ++v)
      for (int u = 0; u < W; ++u) {
        const cv::Point2d p = grid.pixel_center_to_crs(u, v);
        lon(v, u) = p.x;
        lat(v, u) = p.y;
      }
    return;
  }
  const auto exact_rows = [&](const std::vector<double>& us, const std::vector<double>& vs, std::vector<double>& x,
                              std::vector<double>& y) {
    x.resize(us.size() * vs.size());
    y.resize(x.size());
    parallel_for_each_index(vs.size(), default_thread_count(), [&](size_t j) {
      for (size_t i = 0; i < us.size(); ++i) {
        const cv::Point2d p = grid.pixel_center_to_crs(us[i], vs[j]);
        x[j * us.size() + i] = p.x;
        y[j * us.size() + i] = p.y;
      }
      t->forward(us.size(), &x[j * us.size()], &y[j * us.size()], nullptr);
    });
  };
  constexpr int S = 8;
  std::vector<double> nu, nv, cu, cv_;
  for (int u = 0;; u += S) {
    nu.push_back(std::min(u, W - 1));
    if (u >= W - 1) break;
  }
  for (int v = 0;; v += S) {
    nv.push_back(std::min(v, H - 1));
    if (v >= H - 1) break;
  }
  for (size_t i = 0; i + 1 < nu.size(); ++i) cu.push_back((nu[i] + nu[i + 1]) / 2);
  for (size_t j = 0; j + 1 < nv.size(); ++j) cv_.push_back((nv[j] + nv[j + 1]) / 2);
  std::vector<double> nx, ny, cx, cy;
  exact_rows(nu, nv, nx, ny);
  exact_rows(cu, cv_, cx, cy);
  const auto interp = [&](const std::vector<double>& f, double u, double v) {
    const size_t i = std::min(nu.size() - 2, size_t(std::upper_bound(nu.begin(), nu.end(), u) - nu.begin()) - 1);
    const size_t j = std::min(nv.size() - 2, size_t(std::upper_bound(nv.begin(), nv.end(), v) - nv.begin()) - 1);
    const double a = (u - nu[i]) / (nu[i + 1] - nu[i]), b = (v - nv[j]) / (nv[j + 1] - nv[j]);
    const size_t n = nu.size();
    return (1 - a) * (1 - b) * f[j * n + i] + a * (1 - b) * f[j * n + i + 1] + (1 - a) * b * f[(j + 1) * n + i] +
           a * b * f[(j + 1) * n + i + 1];
  };
  bool lattice_ok = nu.size() >= 2 && nv.size() >= 2;
  for (size_t j = 0; lattice_ok && j < cv_.size(); ++j)
    for (size_t i = 0; i < cu.size(); ++i) {
      const double ex = cx[j * cu.size() + i], ey = cy[j * cu.size() + i];
      const double ix = interp(nx, cu[i], cv_[j]), iy = interp(ny, cu[i], cv_[j]);
      if (!(std::abs(ex - ix) <= 1e-9 && std::abs(ey - iy) <= 1e-9)) {
        lattice_ok = false;
        break;
      }
    }
  if (lattice_ok) {
    parallel_for_each_index(size_t(H), default_thread_count(), [&](size_t row) {
      const int v = int(row);
      for (int u = 0; u < W; ++u) {
        lon(v, u) = interp(nx, u, v);
        lat(v, u) = interp(ny, u, v);
      }
    });
    return;
  }
  std::vector<double> all_u(static_cast<size_t>(W)), all_v(static_cast<size_t>(H)), x, y;
  for (int u = 0; u < W; ++u) all_u[size_t(u)] = u;
  for (int v = 0; v < H; ++v) all_v[size_t(v)] = v;
  exact_rows(all_u, all_v, x, y);
  for (size_t i = 0; i < x.size(); ++i) {
    lon.data[i] = x[i];
    lat.data[i] = y[i];
  }
}

// The file's extent in lat/lon, for messages: its four corners and edge midpoints through PROJ.
std::string extent_text(const io::GeoRaster& header, const geo::SharedCrsTransform* t) {
  double lat0 = 90, lat1 = -90, lon0 = 180, lon1 = -180;
  for (double fu : {0.0, 0.5, 1.0})
    for (double fv : {0.0, 0.5, 1.0}) {
      const cv::Point2d p = header.pixel_center_to_crs(fu * header.width - 0.5, fv * header.height - 0.5);
      double x = p.x, y = p.y;
      if (t) t->forward(1, &x, &y, nullptr);
      if (!std::isfinite(x)) continue;
      lon0 = std::min(lon0, x);
      lon1 = std::max(lon1, x);
      lat0 = std::min(lat0, y);
      lat1 = std::max(lat1, y);
    }
  return "lat " + fixed(lat0, 5) + " .. " + fixed(lat1, 5) + ", lon " + fixed(lon0, 5) + " .. " + fixed(lon1, 5);
}

// The file pixels of a circle around a prior: its centre and 32 points on it (on the SkyReg sphere;
// the window is a margin, not a measurement) taken to the grid's CRS and through its geotransform.
struct PixelBox {
  double u0 = INFINITY, v0 = INFINITY, u1 = -INFINITY, v1 = -INFINITY;
  double cu = 0, cv = 0;
};
PixelBox window_pixels(const io::GeoRaster& header, const geo::SharedCrsTransform* t, const GeoWindow& w) {
  std::vector<double> x{w.lon_deg}, y{w.lat_deg};
  const double d = w.radius_m / geo::kSkyRegEarthRadiusM, p1 = w.lat_deg * M_PI / 180, l1 = w.lon_deg * M_PI / 180;
  for (int k = 0; k < 32; ++k) {
    const double az = 2 * M_PI * k / 32;
    const double p2 = std::asin(std::sin(p1) * std::cos(d) + std::cos(p1) * std::sin(d) * std::cos(az));
    const double l2 = l1 + std::atan2(std::sin(az) * std::sin(d) * std::cos(p1), std::cos(d) - std::sin(p1) * std::sin(p2));
    x.push_back(l2 * 180 / M_PI);
    y.push_back(p2 * 180 / M_PI);
  }
  if (t) t->inverse(x.size(), x.data(), y.data(), nullptr);
  PixelBox b;
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i])) continue;
    const cv::Point2d px = header.crs_to_pixel_center(x[i], y[i]);
    if (i == 0) {
      b.cu = px.x;
      b.cv = px.y;
      continue;
    }
    b.u0 = std::min(b.u0, px.x);
    b.u1 = std::max(b.u1, px.x);
    b.v0 = std::min(b.v0, px.y);
    b.v1 = std::max(b.v1, px.y);
  }
  if (!std::isfinite(x[0])) b.cu = b.cv = kNaN;
  return b;
}

// The DSM's height unit: --dem-unit, else the band's unit, else its vertical CRS's, else (a CRS in
// feet with no vertical unit) its axes' unit, else metres; each named in `how`.
double dsm_unit(const TileOptions& o, const io::GeoRaster& dsm, const geo::CrsDescription& crs, std::string& name,
                std::string& how) {
  if (!o.dsm_unit.empty()) {
    const double f = geo::length_unit_m(o.dsm_unit);
    if (!(f > 0)) fail("--dem-unit must be m, ft or ftUS, got '" + o.dsm_unit + "'");
    name = o.dsm_unit;
    how = "--dem-unit";
    return f;
  }
  if (!dsm.unit.empty()) {
    const double f = geo::length_unit_m(dsm.unit);
    if (!(f > 0))
      fail(o.dsm, "its heights are in '" + dsm.unit + "', not a length unit skyreg knows; give --dem-unit m|ft|ftUS");
    name = dsm.unit;
    how = "band unit";
    return f;
  }
  if (crs.vertical_unit_m > 0) {
    name = crs.vertical_unit;
    how = "vertical CRS" + (crs.vertical_name.empty() ? std::string() : " " + crs.vertical_name);
    return crs.vertical_unit_m;
  }
  if (!crs.geographic && std::abs(crs.linear_unit_m - 1.0) > 1e-9) {
    name = crs.linear_unit;
    how = "assumed like its horizontal axes (the file declares no height unit)";
    return crs.linear_unit_m;
  }
  name = "metre";
  how = "assumed (the file declares no height unit)";
  return 1.0;
}

// A raster's header and its CRS described, or one error naming the file.
struct Placed {
  io::GeoRaster header;
  geo::CrsDescription crs;
};
// A grid whose pixels are a mirror image of the ground (the geotransform's determinant is positive:
// south-up, or east to west) is mirrored back, so that the tile looks like the photo (SIFT does not
// match a mirror image). Returns "rows" or "columns", or "" for a grid left as it is.
std::string unmirror(io::GeoRaster& r) {
  auto& g = r.geotransform;
  if (g[1] * g[5] - g[2] * g[4] <= 0) return "";
  const bool rows = g[5] > 0;
  if (rows)
    g = {g[0] + r.height * g[2], g[1], -g[2], g[3] + r.height * g[5], g[4], -g[5]};
  else
    g = {g[0] + r.width * g[1], -g[1], g[2], g[3] + r.width * g[4], -g[4], g[5]};
  for (cv::Mat& b : r.bands) {
    cv::Mat f;
    cv::flip(b, f, rows ? 0 : 1);
    b = f;
  }
  return rows ? "rows" : "columns";
}

Placed read_placed(const std::string& path, const std::string& hint) {
  Placed p{io::read_georeferenced(path, /*read_pixels=*/false, hint), {}};
  try {
    p.crs = geo::describe_crs(p.header.crs_wkt);
  } catch (const Error& e) {
    fail(path, e.what());
  }
  return p;
}

bool same_grid(const io::GeoRaster& a, const io::GeoRaster& b, const geo::CrsDescription& ca,
               const geo::CrsDescription& cb) {
  if (a.width != b.width || a.height != b.height) return false;
  for (int i = 0; i < 6; ++i)
    if (std::abs(a.geotransform[size_t(i)] - b.geotransform[size_t(i)]) >
        1e-9 * (1 + std::abs(a.geotransform[size_t(i)])))
      return false;
  return geo::same_crs(ca.horizontal_wkt, cb.horizontal_wkt);
}
}  // namespace

GeoWindow parse_geo_window(const std::string& text, const std::string& option) {
  std::vector<double> v;
  std::stringstream ss(text);
  for (std::string part; std::getline(ss, part, ',');) {
    char* end = nullptr;
    const double x = std::strtod(part.c_str(), &end);
    if (part.empty() || end == part.c_str() || *end != '\0' || !std::isfinite(x))
      fail(option + " must be LAT,LON or LAT,LON,RADIUS_M (degrees, metres), got '" + text + "'");
    v.push_back(x);
  }
  if (v.size() != 2 && v.size() != 3)
    fail(option + " must be LAT,LON or LAT,LON,RADIUS_M (degrees, metres), got '" + text + "'");
  if (std::abs(v[0]) > 90 || std::abs(v[1]) > 180)
    fail(option + ": latitude must be within +-90 and longitude within +-180, got '" + text + "'");
  GeoWindow w{v[0], v[1], v.size() == 3 ? v[2] : GeoWindow{}.radius_m};
  if (!(w.radius_m > 0 && w.radius_m <= 100000))
    fail(option + ": the radius must be over 0 and at most 100000 m, got '" + text + "'");
  return w;
}

GeoReference load_tile_reference(const TileOptions& o, const geo::EarthModel& earth) {
  const auto [header, crs] =
      read_placed(o.tile, "skyreg needs the tile's CRS; assign it, e.g. gdal_edit.py -a_srs EPSG:32616");
  std::shared_ptr<const geo::SharedCrsTransform> to_lonlat;
  try {
    if (!crs.wgs84_geographic) to_lonlat = std::make_shared<geo::SharedCrsTransform>(crs.horizontal_wkt);
  } catch (const Error& e) {
    fail(o.tile, e.what());
  }
  if (std::abs(header.geotransform[1] * header.geotransform[5] - header.geotransform[2] * header.geotransform[4]) <= 0)
    fail(o.tile, "its geotransform is degenerate (zero pixel size)");
  // The window, in file pixels.
  TileRead read;
  read.crs_name = crs.name;
  read.file_width = header.width;
  read.file_height = header.height;
  read.overviews = header.overviews;
  read.colour_bands = int(header.band_names.size()) - (header.alpha_band ? 1 : 0);
  read.rgb_bands = header.rgb_bands;
  read.rgb_from = header.rgb_from;
  read.w = header.width;
  read.h = header.height;
  if (o.window) {
    const PixelBox b = window_pixels(header, to_lonlat.get(), *o.window);
    if (!(b.cu >= -0.5 && b.cv >= -0.5 && b.cu < header.width - 0.5 && b.cv < header.height - 0.5))
      fail(o.tile, "the prior " + fixed(o.window->lat_deg, 6) + ", " + fixed(o.window->lon_deg, 6) +
                       " is outside the tile (it covers " + extent_text(header, to_lonlat.get()) + ")");
    read.x0 = std::max(0, int(std::floor(b.u0)));
    read.y0 = std::max(0, int(std::floor(b.v0)));
    const int x1 = std::min(header.width, int(std::ceil(b.u1)) + 1), y1 = std::min(header.height, int(std::ceil(b.v1)) + 1);
    read.w = x1 - read.x0;
    read.h = y1 - read.y0;
    if (read.w < 16 || read.h < 16)
      fail(o.tile, "the window around the prior is " + std::to_string(std::max(read.w, 0)) + "x" +
                       std::to_string(std::max(read.h, 0)) + " px, too small to match against; give a larger radius");
  } else if (double(header.width) * header.height > o.max_whole_pixels) {
    fail(o.tile, "is " + std::to_string(header.width) + "x" + std::to_string(header.height) +
                     " px, too large to read whole; give --prior LAT,LON[,RADIUS_M] (or --prior exif) to read the "
                     "part around the drone");
  }
  int out_w = read.w, out_h = read.h;
  if (o.max_side > 0 && std::max(read.w, read.h) > o.max_side) {
    read.scale = double(std::max(read.w, read.h)) / o.max_side;
    out_w = std::max(1, int(std::lround(read.w / read.scale)));
    out_h = std::max(1, int(std::lround(read.h / read.scale)));
  }
  io::GeoRaster tile = read.windowed() || read.scale != 1
                           ? io::read_georaster_window(o.tile, read.x0, read.y0, read.w, read.h, out_w, out_h)
                           : io::read_georaster(o.tile);
  if (read.scale != 1) read.scale = double(read.w) / out_w;  // the scale the rounded size really has
  read.mirrored = unmirror(tile);

  GeoReference r;
  r.earth = earth;
  const auto& c = tile.rgb_bands;
  r.bgr = to_8bit({tile.bands[size_t(c[2])], tile.bands[size_t(c[1])], tile.bands[size_t(c[0])]}, tile.nodata, o.tile);
  const cv::Mat imagery = io::imagery_mask(tile);
  Raster<double> lat, lon;
  grid_lonlat(tile, to_lonlat.get(), lat, lon);

  // Heights on the tile's grid.
  cv::Mat alt(tile.height, tile.width, CV_64F, cv::Scalar(kNaN));
  SurfaceSource& s = r.surface;
  if (!o.dsm.empty()) {
    if (o.ground_alt_m) fail("give either --dem or --ground-alt, not both");
    const auto [dh, dcrs] = read_placed(o.dsm, "skyreg needs the DSM's CRS to place it on the tile");
    if (dh.palette) fail(o.dsm, "is a colour-table image, not heights");
    s.kind = "dsm";
    s.path = o.dsm;
    s.unit_m = dsm_unit(o, dh, dcrs, s.unit, s.unit_from);
    if (same_grid(dh, header, dcrs, crs)) {  // the tile's own grid: the same pixels (window), read alike
      io::GeoRaster d = read.windowed() || read.scale != 1
                                  ? io::read_georaster_window(o.dsm, read.x0, read.y0, read.w, read.h, tile.width,
                                                              tile.height)
                                  : io::read_georaster(o.dsm);
      unmirror(d);  // as the tile was
      d.bands.at(0).convertTo(alt, CV_64F);
      alt.setTo(kNaN, io::no_data(d.bands[0], dh.nodata));
      if (d.mask_band) alt.setTo(kNaN, d.bands.back() == 0);  // the DSM's own mask (the warper honours it too)
      if (dh.scale != 1 || dh.offset != 0) alt = alt * dh.scale + dh.offset;  // NaN stays NaN
    } else {
      s.warped = true;
      io::GeoRaster target = tile;
      target.bands.clear();
      alt = io::warp_band_onto(o.dsm, target);
    }
    alt *= s.unit_m;
    size_t with_imagery = 0, covered = 0;
    for (int v = 0; v < tile.height; ++v)
      for (int u = 0; u < tile.width; ++u) {
        if (!imagery.at<uint8_t>(v, u)) continue;
        ++with_imagery;
        if (std::isfinite(alt.at<double>(v, u))) ++covered;
      }
    s.uncovered_pixels = with_imagery - covered;
    if (covered == 0)
      fail(o.dsm, "does not overlap the tile" + std::string(read.windowed() ? " window" : "") + " (" +
                      o.tile + "): no pixel with imagery gets a height");
  } else if (o.ground_alt_m) {
    if (!std::isfinite(*o.ground_alt_m) || std::abs(*o.ground_alt_m) > 10000)
      fail("--ground-alt must be a height in metres within +-10000");
    s.kind = "flat";
    s.flat_alt_m = *o.ground_alt_m;
    s.unit_from = "--ground-alt";
    alt.setTo(*o.ground_alt_m);
  } else {
    s.kind = "none";
    alt.setTo(0.0);  // lat/lon need no height; the 3D methods refuse a reference without heights
  }

  r.ecef = Raster<Eigen::Vector3d>(tile.height, tile.width, Eigen::Vector3d::Constant(kNaN));
  r.valid = Raster<uint8_t>(tile.height, tile.width, 0);
  for (int v = 0; v < tile.height; ++v)
    for (int u = 0; u < tile.width; ++u) {
      const double h = alt.at<double>(v, u);
      const bool ok = imagery.at<uint8_t>(v, u) && std::isfinite(h) && std::isfinite(lat(v, u)) && std::isfinite(lon(v, u));
      r.valid(v, u) = ok;
      if (ok) r.ecef(v, u) = earth.to_ecef({lat(v, u), lon(v, u), h});
    }
  r.grid = std::move(tile);
  r.grid->bands.clear();  // keep the grid, not a second copy of the pixels
  r.grid_to_lonlat = std::move(to_lonlat);
  r.tile_read = read;
  r.update_geodetic();
  if (s.kind == "none")
    for (size_t i = 0; i < r.geodetic.alt.size(); ++i) r.geodetic.alt.data[i] = kNaN;
  return r;
}

GeoReference load_tile_reference(const std::string& tile_tif, const std::string& dem_tif, const geo::EarthModel& earth) {
  TileOptions o;
  o.tile = tile_tif;
  o.dsm = dem_tif;
  return load_tile_reference(o, earth);
}

}  // namespace skyreg::recon
