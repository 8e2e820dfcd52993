#include "skyreg/dataset/builder.hpp"

#include <Eigen/LU>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <set>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/parallel.hpp"
#include "skyreg/core/progress.hpp"
#include "skyreg/dataset/cameras.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"

namespace fs = std::filesystem;

namespace skyreg::dataset {

namespace {
constexpr double kDeg = M_PI / 180;
constexpr double kInf = std::numeric_limits<double>::infinity();
const double kMetresPerDegree = geo::kSkyRegEarthRadiusM * kDeg;  // for sizing grids and margins only

int thread_count(int t) { return t > 0 ? t : default_thread_count(); }

// PROJ errors name the file whose CRS failed.
geo::CrsTransform crs_transform(const std::string& name, const std::string& from, const std::string& to = "EPSG:4326") {
  try {
    return geo::CrsTransform(from, to);
  } catch (const Error& e) {
    fail(name, e.what());
  }
}

// f(s, t) at n + 1 points along each edge of the unit square.
template <class F>
void unit_square_edges(int n, F&& f) {
  for (int i = 0; i <= n; ++i) {
    const double s = double(i) / n;
    f(s, 0.0);
    f(s, 1.0);
    f(0.0, s);
    f(1.0, s);
  }
}

// The lat/lon box of points given in the transform's source CRS.
GeoBox geographic_box(const geo::CrsTransform& t, std::vector<double> x, std::vector<double> y, const std::string& name) {
  t.forward(x.size(), x.data(), y.data(), nullptr);
  GeoBox b{kInf, kInf, -kInf, -kInf};
  for (size_t i = 0; i < x.size(); ++i) {
    if (!std::isfinite(x[i]) || !std::isfinite(y[i])) continue;
    b.lat_min = std::min(b.lat_min, y[i]);
    b.lat_max = std::max(b.lat_max, y[i]);
    b.lon_min = std::min(b.lon_min, x[i]);
    b.lon_max = std::max(b.lon_max, x[i]);
  }
  if (!std::isfinite(b.lat_min)) fail(name, "its bounds cannot be converted to latitude/longitude");
  return b;
}

// The first surface point below (lat, lon), looking down the earth model's normal from `top_m`.
raycast::Hit down_ray(const SurfaceMesh& s, const raycast::Scene& scene, const geo::EarthModel& earth, double lat,
                      double lon, double top_m) {
  const double p = lat * kDeg, l = lon * kDeg;
  const Eigen::Vector3d up(std::cos(p) * std::cos(l), std::cos(p) * std::sin(l), std::sin(p));
  return scene.intersect(s.to_mesh(earth.to_ecef({lat, lon, top_m})), -up);
}

// Bands 1-3 as 8-bit red, green, blue (a single band is grey).
cv::Mat band_to_8bit(const cv::Mat& band, std::optional<double> nodata) {
  if (band.depth() == CV_8U) return band;
  cv::Mat f;
  band.convertTo(f, CV_64F);
  std::vector<double> sample;
  const size_t n = f.total(), step = std::max<size_t>(1, n / 1000000);
  const double* d = f.ptr<double>();
  for (size_t i = 0; i < n; i += step)
    if (std::isfinite(d[i]) && !(nodata && d[i] == *nodata)) sample.push_back(d[i]);
  if (sample.empty()) return cv::Mat::zeros(band.size(), CV_8U);
  auto quantile = [&](double q) {
    auto it = sample.begin() + std::ptrdiff_t(q * double(sample.size() - 1));
    std::nth_element(sample.begin(), it, sample.end());
    return *it;
  };
  const double lo = quantile(0.005), hi = std::max(quantile(0.995), lo + 1e-9);
  cv::Mat out;
  f.convertTo(out, CV_8U, 255.0 / (hi - lo), -lo * 255.0 / (hi - lo));  // saturating; NaN becomes 0
  return out;
}

uint64_t tile_seed(uint64_t seed, const std::string& name) {  // FNV-1a of the name, mixed with the seed
  uint64_t h = 1469598103934665603ull ^ (seed * 0x9E3779B97F4A7C15ull);
  for (char c : name) {
    h ^= uint8_t(c);
    h *= 1099511628211ull;
  }
  return h;
}

double uniform01(std::mt19937_64& rng) { return double(rng() >> 11) / 9007199254740992.0; }  // 53 bits, portable


// Files named directly, and the files with one of `exts` under folders (but not under `skip`, the
// output folder, whose own tile.tif files must not become inputs); sorted, without repeats.
std::vector<std::string> find_inputs(const std::vector<std::string>& items, const std::set<std::string>& exts,
                                     const std::string& skip) {
  std::set<std::string> out;
  std::error_code skip_ec;
  const fs::path skip_dir = fs::weakly_canonical(skip, skip_ec);
  for (const auto& item : items) {
    if (path_is_directory(item)) {
      std::error_code ec;
      for (fs::recursive_directory_iterator it(item, ec), end; !ec && it != end; it.increment(ec)) {
        std::error_code dir_ec;
        if (!skip_ec && it->is_directory() && fs::weakly_canonical(it->path(), dir_ec) == skip_dir) {
          it.disable_recursion_pending();
          continue;
        }
        if (it->is_regular_file() && exts.count(lower_extension(it->path()))) out.insert(it->path().string());
      }
    } else if (path_exists(item)) {
      out.insert(item);
    } else {
      fail(item, "no such file or folder");
    }
  }
  return {out.begin(), out.end()};
}

// X.laz beside X.las holding as many points is the same survey twice (a decompressed copy kept next
// to its original): only X.las, which reads faster, is used, and that is said.
std::vector<std::string> without_decompressed_twins(const std::vector<std::string>& files,
                                                   std::vector<std::string>& notes) {
  std::map<std::string, std::string> las_by_stem;
  for (const auto& f : files)
    if (lower_extension(f) == ".las") las_by_stem[(fs::path(f).parent_path() / fs::path(f).stem()).string()] = f;
  std::vector<std::string> kept;
  size_t twins = 0;
  std::string example;
  for (const auto& f : files) {
    const auto it = las_by_stem.find((fs::path(f).parent_path() / fs::path(f).stem()).string());
    if (lower_extension(f) == ".laz" && it != las_by_stem.end() &&
        LasReader(f).header().point_count == LasReader(it->second).header().point_count) {
      if (twins++ == 0) example = f;
      continue;
    }
    kept.push_back(f);
  }
  if (twins)
    notes.push_back(std::to_string(twins) + " LAZ file(s) have an uncompressed copy with as many points beside them, "
                    "which is read instead (e.g. " + example + ")");
  return kept;
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ", ") + x;
  return s.empty() ? "(none given)" : s;
}

nlohmann::json matrix_json(const Eigen::MatrixXd& m) {  // nested rows, as camera files take them
  nlohmann::json j = nlohmann::json::array();
  for (int r = 0; r < m.rows(); ++r) {
    std::vector<double> row(size_t(m.cols()));
    for (int c = 0; c < m.cols(); ++c) row[size_t(c)] = m(r, c);
    j.push_back(row);
  }
  return j;
}

// A camera as a camera file entry (cameras.hpp), plus its centre as lat/lon/alt for readers.
nlohmann::json camera_json(const std::string& name, const camera::PinholeCamera& c, const geo::EarthModel& earth) {
  const geo::Geodetic g = earth.to_geodetic(c.center());
  return {{"name", name},     {"width", c.width},     {"height", c.height},         {"K", matrix_json(c.K)},
          {"cam2world", matrix_json(c.cam2world)}, {"center_lat_deg", g.lat_deg}, {"center_lon_deg", g.lon_deg},
          {"center_alt_m", g.alt_m}};
}

// The urban protocol's intrinsics as `skyreg synth` uses them: the SkyReg Urban frames' 73.5 degree
// horizontal field of view (f = 1286.56 px at 1920 px) at any size, principal point at the centre.
Eigen::Matrix3d protocol_intrinsics(int w, int h) {
  const double f = w * 1286.56 / 1920.0;
  Eigen::Matrix3d K;
  K << f, 0, (w - 1) / 2.0, 0, f, (h - 1) / 2.0, 0, 0, 1;
  return K;
}

}  // namespace

GeoBox GeoBox::intersection(const GeoBox& o) const {
  return {std::max(lat_min, o.lat_min), std::max(lon_min, o.lon_min), std::min(lat_max, o.lat_max),
          std::min(lon_max, o.lon_max)};
}

GeoBox GeoBox::expanded(double metres) const {
  const double dlat = metres / kMetresPerDegree;
  const double c = std::cos(std::min(89.0, std::max(std::abs(lat_min), std::abs(lat_max))) * kDeg);
  const double dlon = dlat / c;
  return {lat_min - dlat, lon_min - dlon, lat_max + dlat, lon_max + dlon};
}

GeoBox raster_bounds(const io::GeoRaster& r, const std::string& name) {
  if (!r.has_geotransform || r.crs_wkt.empty()) fail(name, "has no georeferencing");
  const geo::CrsTransform t = crs_transform(name, r.crs_wkt);
  const auto& g = r.geotransform;
  std::vector<double> x, y;
  unit_square_edges(32, [&](double s, double u) {
    const double c = s * r.width, v = u * r.height;  // pixel-corner coordinates
    x.push_back(g[0] + c * g[1] + v * g[2]);
    y.push_back(g[3] + c * g[4] + v * g[5]);
  });
  return geographic_box(t, std::move(x), std::move(y), name);
}

GeographicTile to_geographic_grid(const io::GeoRaster& tile, const std::string& name, const GeoBox* crop, double gsd_m,
                                  int threads) {
  if (tile.bands.empty()) fail(name, "tile has no pixels");
  const geo::CrsTransform to_geo = crs_transform(name, tile.crs_wkt);
  GeoBox box = raster_bounds(tile, name);
  if (crop) box = box.intersection(*crop);
  if (box.empty()) fail(name, "the crop box does not overlap the tile");
  const auto& g = tile.geotransform;
  const double lat_mid = (box.lat_min + box.lat_max) / 2, det = g[1] * g[5] - g[2] * g[4];
  const bool geographic = to_geo.source_linear_unit_m() == 0;
  const double src_gsd = geographic ? std::sqrt(std::abs(det) * std::cos(lat_mid * kDeg)) * kMetresPerDegree
                                    : std::sqrt(std::abs(det)) * to_geo.source_linear_unit_m();
  if (!(src_gsd > 0)) fail(name, "the geotransform is degenerate");

  GeographicTile out;
  double out_gsd = src_gsd;
  int W = 0, H = 0;
  if (geographic && g[2] == 0 && g[4] == 0 && g[1] > 0 && g[5] < 0 && gsd_m <= 0) {
    // Keep the tile's own grid: the window of whole pixels over the box.
    const double eps = 1e-6;
    auto clampi = [](double v, int hi) { return std::clamp(int(v), 0, hi); };
    const int c0 = clampi(std::floor((box.lon_min - g[0]) / g[1] + eps), tile.width);
    const int c1 = clampi(std::ceil((box.lon_max - g[0]) / g[1] - eps), tile.width);
    const int r0 = clampi(std::floor((box.lat_max - g[3]) / g[5] + eps), tile.height);
    const int r1 = clampi(std::ceil((box.lat_min - g[3]) / g[5] - eps), tile.height);
    W = c1 - c0;
    H = r1 - r0;
    out.geotransform = {g[0] + c0 * g[1], g[1], 0, g[3] + r0 * g[5], 0, g[5]};
  } else {
    out_gsd = gsd_m > 0 ? gsd_m : src_gsd;
    const double dlat = out_gsd / kMetresPerDegree, dlon = dlat / std::cos(lat_mid * kDeg);
    W = int(std::ceil((box.lon_max - box.lon_min) / dlon - 1e-9));
    H = int(std::ceil((box.lat_max - box.lat_min) / dlat - 1e-9));
    out.geotransform = {box.lon_min, dlon, 0, box.lat_max, 0, -dlat};
  }
  if (W < 1 || H < 1 || W > 32000 || H > 32000)
    fail(name, "the reference grid would be " + std::to_string(W) + "x" + std::to_string(H) +
                   " pixels (give a pixel size with --gsd)");

  // Red, green, blue at 8 bits, shrunk by area averaging when the grid is much coarser.
  std::vector<cv::Mat> rgb;
  for (size_t b = 0; b < 3; ++b) rgb.push_back(band_to_8bit(tile.bands[size_t(tile.rgb_bands[b])], tile.nodata));
  // 255 where the tile has imagery: not its collar (nodata), opaque in its alpha band, colour table or mask.
  cv::Mat has_data = io::imagery_mask(tile);
  std::array<double, 6> sg = g;
  int sw = tile.width, sh = tile.height;
  if (const int k = int(std::floor(out_gsd / src_gsd + 1e-9)); k >= 2) {
    const int nw = std::max(1, int(std::lround(double(sw) / k))), nh = std::max(1, int(std::lround(double(sh) / k)));
    for (auto& b : rgb) cv::resize(b, b, cv::Size(nw, nh), 0, 0, cv::INTER_AREA);
    cv::resize(has_data, has_data, cv::Size(nw, nh), 0, 0, cv::INTER_NEAREST);
    const double fx = double(sw) / nw, fy = double(sh) / nh;
    sg = {g[0], g[1] * fx, g[2] * fy, g[3], g[4] * fx, g[5] * fy};
    sw = nw;
    sh = nh;
  }
  if (sw >= 32767 || sh >= 32767) fail(name, "the tile is too large to resample at full resolution (give --gsd)");

  // Where each grid pixel's centre falls in the source (fractional pixel-centre coordinates).
  cv::Mat map_x(H, W, CV_32F), map_y(H, W, CV_32F);
  out.inside = Raster<uint8_t>(H, W, 0);
  const double sdet = sg[1] * sg[5] - sg[2] * sg[4];
  parallel_for_chunks(size_t(W) * size_t(H), thread_count(threads), [&](size_t b, size_t e) {
    const geo::CrsTransform from_geo = crs_transform(name, "EPSG:4326", tile.crs_wkt);  // one per thread
    std::vector<double> x(e - b), y(e - b);
    for (size_t i = b; i < e; ++i) {
      x[i - b] = out.lon(double(i % size_t(W)));
      y[i - b] = out.lat(double(i / size_t(W)));
    }
    from_geo.forward(e - b, x.data(), y.data(), nullptr);
    for (size_t i = b; i < e; ++i) {
      const double dx = x[i - b] - sg[0], dy = y[i - b] - sg[3];
      const double c = (sg[5] * dx - sg[2] * dy) / sdet - 0.5, r = (-sg[4] * dx + sg[1] * dy) / sdet - 0.5;
      const int u = int(i % size_t(W)), v = int(i / size_t(W));
      const bool in = std::isfinite(c) && std::isfinite(r) && c >= -0.5 && c < sw - 0.5 && r >= -0.5 && r < sh - 0.5;
      map_x.at<float>(v, u) = in ? float(c) : -1e4f;
      map_y.at<float>(v, u) = in ? float(r) : -1e4f;
      out.inside(v, u) = in;
    }
  });
  std::vector<cv::Mat> bgr(3);
  for (int c = 0; c < 3; ++c)
    cv::remap(rgb[size_t(2 - c)], bgr[size_t(c)], map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  cv::merge(bgr, out.bgr);
  cv::Mat data;
  cv::remap(has_data, data, map_x, map_y, cv::INTER_NEAREST, cv::BORDER_CONSTANT, cv::Scalar(0));
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      if (!data.at<uint8_t>(v, u)) out.inside(v, u) = 0;
      if (!out.inside(v, u)) out.bgr.at<cv::Vec3b>(v, u) = cv::Vec3b(0, 0, 0);
    }
  return out;
}

LasInfo read_las_info(const std::string& path, const std::string& crs_if_none, double z_unit_m, bool force) {
  LasReader r(path);  // checks the header and records
  LasInfo info;
  info.path = path;
  info.points = r.header().point_count;
  info.crs_if_none = crs_if_none;
  info.z_unit_m = z_unit_m;
  if (r.crs().horizontal.empty() && crs_if_none.empty())
    fail(path, "LAS file has no usable CRS" + (r.crs().note.empty() ? std::string() : " (" + r.crs().note + ")") +
                   "; give one with --las-crs, with its vertical part for the heights' unit (e.g. EPSG:2263+6360)");
  // Resolved without the height unit first, to tell whether the file (or --las-crs) states one; the
  // second call only applies --las-z-unit (its CRS is set, so --las-crs is not parsed again).
  const LasCrs stated = resolve_las_crs(r.crs(), crs_if_none, 0, force);
  const LasCrs crs = resolve_las_crs(stated, "", z_unit_m);
  info.crs = crs.horizontal;
  info.crs_given = r.crs().horizontal.empty() || (force && !crs_if_none.empty());
  info.crs_forced = force && !crs_if_none.empty() && !r.crs().horizontal.empty();
  info.z_unit_stated = !stated.vertical_unit_assumed;
  info.vertical_unit_m = crs.vertical_unit_m;
  info.vertical_unit_assumed = crs.vertical_unit_assumed;
  info.uncounted_records = r.header().uncounted_records;
  const geo::CrsTransform t = crs_transform(path, info.crs);
  Eigen::Vector3d lo = r.header().min, hi = r.header().max;
  if (info.points > 0 && lo.x() == hi.x() && lo.y() == hi.y()) {  // a writer that left the bounds unset
    lo.setConstant(kInf);
    hi.setConstant(-kInf);
    std::vector<LasPoint> chunk;
    while (r.read(chunk, 1u << 16))
      for (const auto& p : chunk) {
        lo = lo.cwiseMin(Eigen::Vector3d(p.x, p.y, p.z));
        hi = hi.cwiseMax(Eigen::Vector3d(p.x, p.y, p.z));
      }
    info.bounds_from_points = true;
  }
  std::vector<double> x, y;
  unit_square_edges(8, [&](double s, double u) {
    x.push_back(lo.x() + s * (hi.x() - lo.x()));
    y.push_back(lo.y() + u * (hi.y() - lo.y()));
  });
  info.box = geographic_box(t, std::move(x), std::move(y), path);
  return info;
}

SurfaceMesh region_surface(const std::vector<LasInfo>& las, const GeoBox& region, const geo::EarthModel& earth,
                           const SurfaceOptions& options) {
  std::vector<LasSource> sources;
  for (const auto& l : las) {
    if (l.points == 0 || !l.box.intersects(region)) continue;
    // The region in the file's CRS: the bounding box of its edges, padded a little for their curvature.
    const geo::CrsTransform t = crs_transform(l.path, l.crs);
    LasSource src;
    src.path = l.path;
    src.crs_if_none = l.crs_if_none;
    src.z_unit_m = l.z_unit_m;
    src.crs_force = l.crs_forced;
    PointFilter& f = src.filter;
    f.x_min = f.y_min = kInf;
    f.x_max = f.y_max = -kInf;
    unit_square_edges(16, [&](double s, double u) {
      const double lon = region.lon_min + s * (region.lon_max - region.lon_min);
      const double lat = region.lat_min + u * (region.lat_max - region.lat_min);
      Eigen::Vector3d p;
      try {
        p = t.inverse({lon, lat, 0});
      } catch (const Error&) {
        return;  // outside the projection's domain
      }
      f.x_min = std::min(f.x_min, p.x());
      f.x_max = std::max(f.x_max, p.x());
      f.y_min = std::min(f.y_min, p.y());
      f.y_max = std::max(f.y_max, p.y());
    });
    if (!(f.x_max >= f.x_min && f.y_max >= f.y_min)) continue;
    const double pad_x = 0.01 * (f.x_max - f.x_min), pad_y = 0.01 * (f.y_max - f.y_min);
    f.x_min -= pad_x;
    f.x_max += pad_x;
    f.y_min -= pad_y;
    f.y_max += pad_y;
    sources.push_back(std::move(src));
  }
  if (sources.empty()) {
    size_t empty = 0;
    for (const auto& l : las) empty += l.points == 0;
    fail("no LAS file covers the tile and its margin" +
         (empty ? " (" + std::to_string(empty) + " of the " + std::to_string(las.size()) +
                      " LAS files given hold no points at all)"
                : std::string()));
  }
  const std::vector<PointTile> tiles = sample_las_files(sources, options.max_points, options.seed);
  size_t kept = 0;
  uint64_t dropped = 0;
  for (const auto& t : tiles) {
    kept += t.xyz.size();
    dropped += t.dropped;
  }
  if (kept == 0 && dropped > 0)
    fail("all " + std::to_string(dropped) + " LiDAR points inside the tile and its margin are noise (class 7 or 18) "
         "or withheld");
  if (kept == 0) fail("the LAS files around the tile hold no points inside it and its margin");
  return build_surface_mesh(tiles, earth, options);
}

double surface_top_m(const SurfaceMesh& s, const geo::EarthModel& earth) {
  double top = -kInf;
  for (const auto& v : s.mesh.vertices) top = std::max(top, earth.to_geodetic(s.to_ecef(v.cast<double>())).alt_m);
  return top;
}

DepthView cast_view(const SurfaceMesh& s, const raycast::Scene& scene, const camera::PinholeCamera& cam,
                    const geo::EarthModel& earth, int threads) {
  const int W = cam.width, H = cam.height;
  DepthView out;
  out.depth = Raster<double>(H, W, std::nan(""));
  out.gps = io::LatLonMap::unknown(W, H);
  const Eigen::Matrix3d pixel_to_dir = cam.rotation() * cam.K.inverse();
  const Eigen::Vector3d c = s.to_mesh(cam.center()), axis = cam.optical_axis_world();
  std::atomic<size_t> hits{0};
  parallel_for_each_index(size_t(H), thread_count(threads), [&](size_t row) {
    const int v = int(row);
    size_t n = 0;
    for (int u = 0; u < W; ++u) {
      const Eigen::Vector3d d = (pixel_to_dir * Eigen::Vector3d(u, v, 1)).normalized();
      const raycast::Hit h = scene.intersect(c, d);
      if (!h.hit) continue;
      ++n;
      out.depth(v, u) = (h.point - c).dot(axis);
      const geo::Geodetic g = earth.to_geodetic(s.to_ecef(h.point));
      out.gps.lat(v, u) = g.lat_deg;
      out.gps.lon(v, u) = g.lon_deg;
      out.gps.alt(v, u) = g.alt_m;
      out.gps.valid(v, u) = 1;
    }
    hits += n;
  });
  out.hits = hits;
  return out;
}

Raster<double> cast_dsm(const SurfaceMesh& s, const raycast::Scene& scene, const GeographicTile& grid,
                        const geo::EarthModel& earth, int threads) {
  const double top = surface_top_m(s, earth) + 50;
  Raster<double> alt(grid.height(), grid.width(), std::nan(""));
  parallel_for_each_index(size_t(grid.height()), thread_count(threads), [&](size_t row) {
    const int v = int(row);
    for (int u = 0; u < grid.width(); ++u) {
      const raycast::Hit h = down_ray(s, scene, earth, grid.lat(v), grid.lon(u), top);
      if (h.hit) alt(v, u) = earth.to_geodetic(s.to_ecef(h.point)).alt_m;
    }
  });
  return alt;
}

// ---------------------------------------------------------------------------------------------------
// run_build

namespace {

struct TileInput {
  std::string path, name;
  io::GeoRaster header;  // size and georeferencing, no pixels
  GeoBox box;            // of the footprint, within the crop
};

// A file as it was when a tile was built from it: a re-run compares these to tell changed inputs.
nlohmann::json file_identity(const std::string& path) {
  const FileIdentity id = skyreg::file_identity(path);
  return {{"name", fs::path(path).filename().string()}, {"bytes", id.bytes}, {"fnv1a_ends", id.fnv1a_ends}};
}

struct QueryOutcome {
  enum Kind { Built, Existing, Skipped } kind = Skipped;
  std::string reason;     // why it was skipped
  nlohmann::json entry;   // its manifest entry
  uint64_t rays = 0;
};

struct Slot {            // one query of a tile
  std::string query;     // query_NNN
  QueryCamera cam;
  std::string reason;    // why there is no camera (protocol placement failed)
};

class Builder {
 public:
  explicit Builder(const BuildOptions& o) : o_(o), settings_(settings_json(o)) {}
  BuildSummary run();

 private:
  static nlohmann::json settings_json(const BuildOptions& o);
  void check_options() const;
  void build_tile(const TileInput& t, const std::vector<QueryCamera>& cams, Progress& progress);
  QueryOutcome build_query(const TileInput& t, const Slot& slot, const SurfaceMesh& s, const raycast::Scene& scene,
                           const GeographicTile& ref, int threads) const;
  std::vector<Slot> protocol_slots(const TileInput& t, const SurfaceMesh& s, const raycast::Scene& scene) const;
  std::string place(const SurfaceMesh& s, const raycast::Scene& scene, double top, double lat, double lon, double yaw,
                    camera::PinholeCamera& cam) const;
  std::string user_image(const std::string& camera_name) const;
  bool tile_complete(const nlohmann::json& rec) const;
  nlohmann::json tile_inputs(const TileInput& t) const;
  void write_reference(const fs::path& dir, const GeographicTile& ref, const Raster<double>& dsm) const;
  GeographicTile load_reference(const fs::path& dir) const;
  void write_manifest() const;
  void note_las_assumptions();

  const BuildOptions& o_;
  const nlohmann::json settings_;
  std::vector<LasInfo> las_;
  std::vector<TileInput> tiles_;
  std::vector<geo::Geodetic> points_;
  nlohmann::json global_skips_ = nlohmann::json::array();
  BuildSummary summary_;
};

nlohmann::json Builder::settings_json(const BuildOptions& o) {
  nlohmann::json crop = nullptr;
  if (o.crop) crop = {o.crop->lat_min, o.crop->lon_min, o.crop->lat_max, o.crop->lon_max};
  nlohmann::json j = {{"earth", o.earth.name()},   {"seed", o.seed},          {"size", {o.width, o.height}},
          {"cameras", o.cameras},      {"protocol", o.cameras.empty() ? o.protocol : ""},
          {"points", o.points},        {"per_tile", o.per_tile},  {"agl_m", o.agl_m},
          {"pitch_deg", o.pitch_deg},  {"images", o.images},      {"max_points", o.max_points},
          {"max_edge_m", o.max_edge_m}, {"margin_m", o.margin_m}, {"gsd_m", o.gsd_m},
          {"crop", crop},              {"las_crs", o.las_crs}};
  // Settings added later are recorded only when set, so that folders built before still resume.
  if (!o.las_z_unit.empty()) j["las_z_unit"] = o.las_z_unit;
  if (o.las_crs_force) j["las_crs_force"] = true;
  return j;
}

void Builder::check_options() const {
  if (o_.out.empty()) fail("--out is required");
  if (o_.width < 16 || o_.height < 16 || o_.width > 8192 || o_.height > 8192)
    fail("--size must be between 16x16 and 8192x8192, got " + std::to_string(o_.width) + "x" + std::to_string(o_.height));
  if (o_.shard_count < 1 || o_.shard_index < 0 || o_.shard_index >= o_.shard_count) fail("--shard must be i/n with 0 <= i < n");
  if (o_.cameras.empty() && o_.protocol != "urban") fail("unknown protocol '" + o_.protocol + "' (use urban, or give --cameras)");
  if (o_.per_tile < 1) fail("--per-tile must be at least 1");
  if (!(o_.pitch_deg > 0 && o_.pitch_deg <= 90) || !(o_.agl_m > 0)) fail("the protocol needs a pitch in (0, 90] and a positive height");
  if (!(o_.max_edge_m > 0)) fail("--max-edge must be positive");
  if (!(o_.margin_m >= 0)) fail("--margin must not be negative");
  if (o_.crop && o_.crop->empty()) fail("--crop must be LAT_MIN,LON_MIN,LAT_MAX,LON_MAX with min < max");
  if (!o_.images.empty() && !path_is_directory(o_.images)) fail(o_.images, "not a folder");
}

std::string Builder::user_image(const std::string& camera_name) const {
  if (o_.images.empty()) return "";
  for (const char* ext : {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".PNG", ".JPG", ".JPEG", ".TIF", ".TIFF"}) {
    const std::string p = (fs::path(o_.images) / (camera_name + ext)).string();
    if (path_exists(p)) return p;
  }
  return "";
}

// The urban protocol's camera looking at ground point (lat, lon) from heading `yaw`, or why there is none.
std::string Builder::place(const SurfaceMesh& s, const raycast::Scene& scene, double top, double lat, double lon,
                           double yaw, camera::PinholeCamera& cam) const {
  const raycast::Hit g = down_ray(s, scene, o_.earth, lat, lon, top);
  if (!g.hit) return "no LiDAR surface under the ground point";
  const Eigen::Vector3d target = s.to_ecef(g.point);
  const geo::EnuFrame enu(o_.earth.to_geodetic(target), o_.earth);
  const Eigen::Matrix3d R = enu.enu_to_ecef_rotation() * attitude_to_enu(yaw, o_.pitch_deg, 0);
  const Eigen::Vector3d centre = target - R.col(2) * (o_.agl_m / std::sin(o_.pitch_deg * kDeg));
  const raycast::Hit h = scene.intersect(s.to_mesh(centre), R.col(2));
  if (!h.hit || (s.to_ecef(h.point) - target).norm() > 1.0) return "the principal ray does not reach the ground point";
  if (scene.intersect(s.to_mesh(centre), enu.enu_to_ecef_rotation().col(2)).hit) return "the camera would be under the surface";
  cam.width = o_.width;
  cam.height = o_.height;
  cam.K = protocol_intrinsics(o_.width, o_.height);
  cam.cam2world.setIdentity();
  cam.cam2world.topLeftCorner<3, 3>() = R;
  cam.cam2world.topRightCorner<3, 1>() = centre;
  return "";
}

std::vector<Slot> Builder::protocol_slots(const TileInput& t, const SurfaceMesh& s, const raycast::Scene& scene) const {
  std::mt19937_64 rng(tile_seed(o_.seed, t.name) + 1);
  const double top = surface_top_m(s, o_.earth) + 50;
  // Ground points must lie on the tile's own pixels (a projected tile's lat/lon box has empty corners).
  const geo::CrsTransform to_tile = crs_transform(t.path, "EPSG:4326", t.header.crs_wkt);
  auto on_tile = [&](double lat, double lon) {
    if (!t.box.contains(lat, lon)) return false;
    try {
      const Eigen::Vector3d p = to_tile.forward({lon, lat, 0});
      const cv::Point2d px = t.header.crs_to_pixel_center(p.x(), p.y());
      return px.x >= -0.5 && px.x < t.header.width - 0.5 && px.y >= -0.5 && px.y < t.header.height - 0.5;
    } catch (const Error&) {
      return false;
    }
  };
  std::vector<Slot> slots;
  if (!o_.points.empty()) {
    // Ground points from the list that lie in this tile: a seeded subset of per_tile, in list order.
    std::vector<size_t> here;
    for (size_t i = 0; i < points_.size(); ++i)
      if (on_tile(points_[i].lat_deg, points_[i].lon_deg)) here.push_back(i);
    for (size_t k : random_subset(here.size(), size_t(o_.per_tile), tile_seed(o_.seed, t.name))) {
      const geo::Geodetic& p = points_[here[k]];
      Slot slot;
      slot.query = numbered_name("query", slots.size());
      slot.cam.name = slot.query;
      for (int attempt = 0; attempt < 12; ++attempt) {  // a few headings before giving the point up
        slot.reason = place(s, scene, top, p.lat_deg, p.lon_deg, 360 * uniform01(rng), slot.cam.camera);
        if (slot.reason.empty()) break;
      }
      if (!slot.reason.empty()) {
        char where[96];
        std::snprintf(where, sizeof where, " (ground point %.7f, %.7f)", p.lat_deg, p.lon_deg);
        slot.reason += where;
      }
      slots.push_back(std::move(slot));
    }
    return slots;
  }
  // Uniform over the tile, away from its edges by up to 80 m (as `skyreg synth` does).
  const double side_m = std::min((t.box.lat_max - t.box.lat_min) * kMetresPerDegree,
                                 (t.box.lon_max - t.box.lon_min) * kMetresPerDegree *
                                     std::cos((t.box.lat_min + t.box.lat_max) / 2 * kDeg));
  const GeoBox inner = t.box.expanded(-std::min(80.0, side_m / 4));
  for (int q = 0; q < o_.per_tile; ++q) {
    Slot slot;
    slot.query = numbered_name("query", size_t(q));
    slot.cam.name = slot.query;
    for (int attempt = 0; attempt < 200; ++attempt) {
      const double lat = inner.lat_min + uniform01(rng) * (inner.lat_max - inner.lat_min);
      const double lon = inner.lon_min + uniform01(rng) * (inner.lon_max - inner.lon_min);
      const double yaw = 360 * uniform01(rng);
      if (!on_tile(lat, lon)) {
        slot.reason = "the ground point is outside the tile's pixels";
        continue;
      }
      slot.reason = place(s, scene, top, lat, lon, yaw, slot.cam.camera);
      if (slot.reason.empty()) break;
    }
    if (!slot.reason.empty()) slot.reason = "no camera could be placed in 200 tries (last: " + slot.reason + ")";
    slots.push_back(std::move(slot));
  }
  return slots;
}

// The files a tile is built from: its GeoTIFF and the LAS files whose bounds meet it and its margin.
nlohmann::json Builder::tile_inputs(const TileInput& t) const {
  const GeoBox region = t.box.expanded(o_.margin_m);
  nlohmann::json las = nlohmann::json::array();
  for (const auto& l : las_)
    if (l.box.intersects(region)) {
      nlohmann::json id = file_identity(l.path);
      id["crs"] = l.crs;
      las.push_back(std::move(id));
    }
  return {{"tile", file_identity(t.path)}, {"las", las}};
}

bool Builder::tile_complete(const nlohmann::json& rec) const {
  if (!rec.value("complete", false)) return false;
  if (rec.contains("skip_reason")) return true;
  const fs::path out(o_.out), ref = out / rec.at("name").get<std::string>() / "reference";
  for (const char* f : {"tile.tif", "dsm.tif", "tile_gps.npz", "tile.png"})
    if (!path_exists((ref / f).string())) return false;
  for (const auto& q : rec.at("queries"))
    if (!path_exists((out / q.at("npz").get<std::string>()).string()) ||
        !path_exists((out / q.at("image").get<std::string>()).string()))
      return false;
  return true;
}

void Builder::write_reference(const fs::path& dir, const GeographicTile& ref, const Raster<double>& dsm) const {
  io::GeoRaster rgb;
  rgb.width = ref.width();
  rgb.height = ref.height();
  rgb.geotransform = ref.geotransform;
  rgb.has_geotransform = true;
  rgb.crs_wkt = "EPSG:4326";  // lat/lon on the data's Earth model, labelled as GIS tools expect (like synth)
  std::vector<cv::Mat> ch;
  cv::split(ref.bgr, ch);
  rgb.bands = {ch[2], ch[1], ch[0]};
  rgb.band_names = {"red", "green", "blue"};
  rgb.metadata = {{"SKYREG_EARTH", o_.earth.name()}};
  io::LatLonMap gps;
  gps.lat = Raster<double>(ref.height(), ref.width());
  gps.lon = gps.lat;
  gps.alt = Raster<double>(ref.height(), ref.width(), std::nan(""));
  gps.valid = Raster<uint8_t>(ref.height(), ref.width(), 0);
  cv::Mat alt(ref.height(), ref.width(), CV_32F);
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u) {
      gps.lat(v, u) = ref.lat(v);
      gps.lon(v, u) = ref.lon(u);
      const bool ok = ref.inside(v, u) && std::isfinite(dsm(v, u));
      gps.valid(v, u) = ok;
      if (ok) gps.alt(v, u) = dsm(v, u);
      alt.at<float>(v, u) = ok ? float(dsm(v, u)) : std::nanf("");
    }
  io::GeoRaster d = rgb;
  d.bands = {alt};
  d.band_names = {"surface altitude (m)"};
  d.metadata = {{"SKYREG_EARTH", o_.earth.name()},
                {"SKYREG_HEIGHTS", "over the LAS files' own vertical datum, no geoid shift applied"}};
  d.nodata = std::nan("");
  io::write_latlon_npz((dir / "tile_gps.npz").string(), gps);  // the grid's lat/lon: no Earth model of their own
  io::write_geotiff((dir / "dsm.tif").string(), d);
  io::write_image((dir / "tile.png").string(), ref.bgr);
  io::write_geotiff((dir / "tile.tif").string(), rgb);
}

GeographicTile Builder::load_reference(const fs::path& dir) const {
  const io::GeoRaster r = io::read_georeferenced((dir / "tile.tif").string());
  if (r.bands.size() < 3) fail((dir / "tile.tif").string(), "expected an RGB reference tile");
  GeographicTile t;
  cv::merge(std::vector<cv::Mat>{r.bands[2], r.bands[1], r.bands[0]}, t.bgr);
  t.geotransform = r.geotransform;
  t.inside = Raster<uint8_t>(r.height, r.width, 1);
  return t;
}

// A stand-in drone image when the user has none: the reference draped over the surface.
cv::Mat draped_image(const DepthView& view, const GeographicTile& ref) {
  const int H = view.depth.rows, W = view.depth.cols;
  cv::Mat mx(H, W, CV_32F), my(H, W, CV_32F);
  const auto& g = ref.geotransform;
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u) {
      const bool ok = view.gps.valid(v, u);
      mx.at<float>(v, u) = ok ? float((view.gps.lon(v, u) - g[0]) / g[1] - 0.5) : -1e4f;
      my.at<float>(v, u) = ok ? float((view.gps.lat(v, u) - g[3]) / g[5] - 0.5) : -1e4f;
    }
  cv::Mat img;
  cv::remap(ref.bgr, img, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(128, 128, 128));
  for (int v = 0; v < H; ++v)
    for (int u = 0; u < W; ++u)
      if (!view.gps.valid(v, u)) img.at<cv::Vec3b>(v, u) = cv::Vec3b(225, 185, 160);  // sky
  return img;
}

QueryOutcome Builder::build_query(const TileInput& t, const Slot& slot, const SurfaceMesh& s, const raycast::Scene& scene,
                                  const GeographicTile& ref, int threads) const {
  QueryOutcome r;
  if (!slot.reason.empty()) {
    r.reason = slot.reason;
    return r;
  }
  const std::string npz_rel = t.name + "/queries/" + slot.query + ".npz", png_rel = t.name + "/queries/" + slot.query + ".png";
  const std::string npz = (fs::path(o_.out) / npz_rel).string(), png = (fs::path(o_.out) / png_rel).string();
  const camera::PinholeCamera& cam = slot.cam.camera;
  const std::string image = user_image(slot.cam.name);
  r.entry = {{"name", slot.query}, {"image", png_rel}, {"npz", npz_rel},
             {"image_source", image.empty() ? "draped reference" : image},
             {"camera", camera_json(slot.cam.name, cam, o_.earth)}};
  if (path_exists(npz) && path_exists(png)) {  // written by an earlier run (both are renamed into place whole)
    r.kind = QueryOutcome::Existing;
    return r;
  }
  const geo::Geodetic c = o_.earth.to_geodetic(cam.center());
  const double p = c.lat_deg * kDeg, l = c.lon_deg * kDeg;
  const Eigen::Vector3d up(std::cos(p) * std::cos(l), std::cos(p) * std::sin(l), std::sin(p));
  if (const raycast::Hit h = scene.intersect(s.to_mesh(cam.center()), up); h.hit) {
    char why[160];
    std::snprintf(why, sizeof why, "the camera (%.1f m) is %.1f m below the LiDAR surface; check its altitude and vertical datum",
                  c.alt_m, h.t);
    r.reason = why;
    return r;
  }
  const DepthView view = cast_view(s, scene, cam, o_.earth, threads);
  r.rays = uint64_t(cam.width) * uint64_t(cam.height);
  if (view.hits == 0) {
    r.reason = "no ray hits the LiDAR surface (the camera looks at the sky or away from the LiDAR coverage)";
    return r;
  }
  cv::Mat bgr;
  if (!image.empty()) {
    bgr = io::read_image_bgr(image);
    if (bgr.cols != cam.width || bgr.rows != cam.height) {
      r.reason = image + " is " + std::to_string(bgr.cols) + "x" + std::to_string(bgr.rows) + " but the camera is " +
                 std::to_string(cam.width) + "x" + std::to_string(cam.height);
      return r;
    }
  } else {
    bgr = draped_image(view, ref);
  }
  io::write_image(png, bgr);
  io::write_eval_npz(npz, io::EvalNpz::of_view(view.gps, cam, o_.earth), o_.compress, &view.depth);
  r.kind = QueryOutcome::Built;
  return r;
}

void Builder::build_tile(const TileInput& t, const std::vector<QueryCamera>& cams, Progress& progress) {
  const fs::path out(o_.out), dir = out / t.name;
  const std::string scene_json = (dir / "scene.json").string();
  const size_t units = 1 + (o_.cameras.empty() ? size_t(o_.per_tile) : cams.size());
  const nlohmann::json inputs = tile_inputs(t);
  if (path_exists(scene_json)) {
    const nlohmann::json old = io::read_json(scene_json);
    if (old.value("settings", nlohmann::json()) != settings_)
      fail(scene_json, "was built with other settings; use another --out, or delete the folder to rebuild it");
    // A record from before inputs were recorded is taken as built from these.
    const bool same_inputs = !old.contains("inputs") || old["inputs"] == inputs;
    if (same_inputs && tile_complete(old)) {
      ++summary_.tiles_complete;
      summary_.queries_existing += old.value("queries", nlohmann::json::array()).size();
      progress.advance(units, t.name + " (complete)");
      return;
    }
    if (!same_inputs) {  // LAS files added, removed or changed, or the tile itself: nothing of it still holds
      std::error_code ec;
      fs::remove_all(dir / "reference", ec);
      fs::remove_all(dir / "queries", ec);
      if (ec) fail((dir / "queries").string(), "cannot clear the tile's old files: " + ec.message());
      ++summary_.tiles_rebuilt;
    }
  }
  ensure_directory((dir / "reference").string());
  ensure_directory((dir / "queries").string());
  remove_stale_temporaries((dir / "reference").string());  // a killed run's partial writes
  remove_stale_temporaries((dir / "queries").string());
  nlohmann::json rec = {{"name", t.name}, {"source", t.path}, {"settings", settings_}, {"inputs", inputs},
                        {"split", "test"}, {"complete", false}, {"references", {t.name + "/reference/tile.tif"}}};
  io::write_json(scene_json, rec);  // states the settings before any other file of the tile exists

  const auto t0 = std::chrono::steady_clock::now();
  SurfaceOptions so;
  so.max_points = o_.max_points;
  so.max_edge_m = o_.max_edge_m;
  so.seed = tile_seed(o_.seed, t.name);
  so.threads = o_.threads;
  const GeoBox region = t.box.expanded(o_.margin_m);
  std::optional<SurfaceMesh> surface;
  try {
    surface = region_surface(las_, region, o_.earth, so);
  } catch (const Error& e) {  // no coverage, or nothing to triangulate: the tile is a skip
    rec["complete"] = true;
    rec["skip_reason"] = e.what();
    rec["queries"] = nlohmann::json::array();
    io::write_json(scene_json, rec);
    summary_.skips.push_back({t.name, "", e.what()});
    progress.advance(units, t.name + " (skipped)");
    return;
  }
  const SurfaceMesh& s = *surface;
  const raycast::Scene scene(s.mesh);
  summary_.surface_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::json las_used = nlohmann::json::array();
  for (const auto& l : las_)
    if (l.points > 0 && l.box.intersects(region)) las_used.push_back(l.path);
  rec["surface"] = {{"las", las_used},
                    {"input_points", s.input_points},
                    {"used_points", s.used_points},
                    {"triangles", s.mesh.triangle_count()},
                    {"origin", {s.origin.lat_deg, s.origin.lon_deg, s.origin.alt_m}}};

  // The reference, unless a previous run wrote it.
  const fs::path ref_dir = dir / "reference";
  bool have_ref = true;
  for (const char* f : {"tile.tif", "dsm.tif", "tile_gps.npz", "tile.png"}) have_ref = have_ref && path_exists((ref_dir / f).string());
  GeographicTile ref;
  if (have_ref) {
    ref = load_reference(ref_dir);
  } else {
    ref = to_geographic_grid(io::read_georeferenced(t.path), t.path, o_.crop ? &*o_.crop : nullptr, o_.gsd_m, o_.threads);
    write_reference(ref_dir, ref, cast_dsm(s, scene, ref, o_.earth, o_.threads));
    summary_.rays += uint64_t(ref.width()) * uint64_t(ref.height());
  }
  progress.advance(1, t.name + " reference");

  std::vector<Slot> slots;
  if (o_.cameras.empty()) {
    slots = protocol_slots(t, s, scene);
  } else {
    for (const auto& c : cams) slots.push_back({numbered_name("query", slots.size()), c, ""});
  }
  // Queries in parallel, one thread each when there are enough: compressing an NPZ is single-threaded
  // and costs about as much as casting its rays.
  std::vector<QueryOutcome> outcomes(slots.size());
  const int threads = thread_count(o_.threads), inner = slots.size() >= size_t(threads) ? 1 : threads;
  parallel_for_each_index(slots.size(), threads, [&](size_t i) {
    outcomes[i] = build_query(t, slots[i], s, scene, ref, inner);
    progress.advance(1, t.name + " " + slots[i].query);
  });
  nlohmann::json queries = nlohmann::json::array(), skipped = nlohmann::json::array();
  for (size_t i = 0; i < slots.size(); ++i) {
    const Slot& slot = slots[i];
    const QueryOutcome& q = outcomes[i];
    summary_.rays += q.rays;
    if (q.kind == QueryOutcome::Skipped) {
      skipped.push_back({{"query", slot.query}, {"camera_name", slot.cam.name}, {"reason", q.reason}});
      summary_.skips.push_back({t.name, slot.query + (slot.cam.name != slot.query ? " (" + slot.cam.name + ")" : ""), q.reason});
      continue;
    }
    (q.kind == QueryOutcome::Built ? summary_.queries_built : summary_.queries_existing)++;
    queries.push_back(q.entry);
  }
  rec["queries"] = queries;
  rec["skipped"] = skipped;
  rec["complete"] = true;
  io::write_json(scene_json, rec);
}

// The manifest of every tile finished so far (by any shard), rebuilt from their scene.json records.
void Builder::write_manifest() const {
  nlohmann::json scenes = nlohmann::json::array(), pairs = nlohmann::json::array(), incomplete = nlohmann::json::array();
  nlohmann::json skipped = global_skips_;
  for (const auto& t : tiles_) {
    const std::string p = (fs::path(o_.out) / t.name / "scene.json").string();
    nlohmann::json rec = path_exists(p) ? io::read_json(p) : nlohmann::json::object();
    if (!rec.value("complete", false) || rec.value("settings", nlohmann::json()) != settings_) {
      incomplete.push_back(t.name);
      continue;
    }
    rec.erase("settings");
    if (rec.contains("skip_reason")) skipped.push_back({{"tile", t.name}, {"reason", rec["skip_reason"]}});
    for (const auto& s : rec.value("skipped", nlohmann::json::array()))
      skipped.push_back({{"tile", t.name}, {"query", s["query"]}, {"camera_name", s["camera_name"]}, {"reason", s["reason"]}});
    for (const auto& q : rec.value("queries", nlohmann::json::array()))
      pairs.push_back({{"query", q["npz"]}, {"query_image", q["image"]}, {"reference", rec["references"][0]}, {"split", "test"}});
    scenes.push_back(rec);
  }
  const nlohmann::json manifest = {{"tool", "skyreg build"}, {"earth", o_.earth.name()}, {"seed", o_.seed},
                                   {"size", {o_.width, o_.height}}, {"settings", settings_}, {"scenes", scenes},
                                   {"pairs", pairs}, {"skipped", skipped}, {"incomplete", incomplete},
                                   {"notes", summary_.notes}};
  io::write_json((fs::path(o_.out) / "manifest.json").string(), manifest);
}

// What was taken for the LAS files' CRS and heights, said once per kind with a count and an example.
void Builder::note_las_assumptions() {
  std::map<std::string, std::pair<size_t, std::string>> seen;  // message -> (files, first file)
  const auto note = [&](const std::string& message, const std::string& path) {
    auto& e = seen[message];
    if (e.first++ == 0) e.second = path;
  };
  for (const auto& l : las_) {
    std::string m;
    if (l.crs_forced) {
      m = "state a CRS of their own, replaced by --las-crs " + l.crs_if_none + " (--las-crs-force)";
    } else if (l.crs_given) {
      m = "state no CRS: read in --las-crs " + l.crs_if_none;
    } else if (!o_.las_crs.empty()) {
      m = "state a CRS of their own (" + (l.crs.size() > 40 ? l.crs.substr(0, 40) + "..." : l.crs) +
          "), used instead of --las-crs, which is for files that state none (--las-crs-force replaces it)";
    }
    if (!m.empty()) note(m, l.path);
    if (l.z_unit_stated && !o_.las_z_unit.empty()) note("state their heights' unit, used instead of --las-z-unit", l.path);
    if (l.uncounted_records)
      note("hold more point records than their headers count: only the counted ones are read (rewrite the header, "
           "e.g. with `pdal translate`)",
           l.path);
    if (l.bounds_from_points) note("have empty x/y bounds in their headers: the bounds were read from the points", l.path);
    if (l.vertical_unit_assumed && std::abs(l.vertical_unit_m - 1) > 1e-9) {
      char b[200];
      std::snprintf(b, sizeof b, "state no vertical unit: heights taken in the horizontal CRS's unit (%.10g m); "
                    "give --las-z-unit if that is wrong", l.vertical_unit_m);
      note(b, l.path);
    }
  }
  for (const auto& [m, e] : seen)
    summary_.notes.push_back(std::to_string(e.first) + " LAS file(s) " + m + " (e.g. " + e.second + ")");
}

BuildSummary Builder::run() {
  const auto t0 = std::chrono::steady_clock::now();
  check_options();
  // Every input is checked before anything is built, so bad input fails at once with one clear line.
  const std::vector<std::string> las_files =
      without_decompressed_twins(find_inputs(o_.las, {".las", ".laz"}, o_.out), summary_.notes);
  if (las_files.empty()) fail(join(o_.las), "no LAS files found (looked for *.las and *.laz)");
  double z_unit_m = 0;
  if (!o_.las_z_unit.empty() && !((z_unit_m = geo::length_unit_m(o_.las_z_unit)) > 0))
    fail("--las-z-unit must be m, ft or ftUS, got '" + o_.las_z_unit + "'");
  if (o_.las_crs_force && o_.las_crs.empty()) fail("--las-crs-force needs --las-crs");
  for (const auto& f : las_files) las_.push_back(read_las_info(f, o_.las_crs, z_unit_m, o_.las_crs_force));
  note_las_assumptions();
  const std::vector<std::string> tile_files = find_inputs(o_.tiles, {".tif", ".tiff"}, o_.out);
  if (tile_files.empty()) fail(join(o_.tiles), "no tile GeoTIFF found (looked for *.tif and *.tiff)");
  std::map<std::string, std::string> by_name;
  for (const auto& f : tile_files) {
    TileInput t;
    t.path = f;
    t.name = fs::path(f).stem().string();
    if (by_name.count(t.name)) fail(f, "two tiles are named '" + t.name + "' (the other is " + by_name[t.name] + ")");
    by_name[t.name] = f;
    t.header = io::read_georeferenced(f, false);
    t.box = raster_bounds(t.header, f);
    if (o_.crop) {
      t.box = t.box.intersection(*o_.crop);
      if (t.box.empty()) {
        global_skips_.push_back({{"tile", t.name}, {"reason", "outside the crop box"}});
        continue;
      }
    }
    tiles_.push_back(t);
  }
  std::vector<QueryCamera> cameras;
  if (!o_.cameras.empty()) cameras = read_camera_file(o_.cameras, o_.earth, o_.width, o_.height);
  if (!o_.points.empty()) points_ = read_points_csv(o_.points);

  // File cameras belong to the tile they name, else to the first tile under their centre.
  std::vector<std::vector<QueryCamera>> per_tile(tiles_.size());
  for (const auto& c : cameras) {
    const geo::Geodetic g = o_.earth.to_geodetic(c.camera.center());
    size_t k = 0;
    for (; k < tiles_.size(); ++k)
      if (c.tile.empty() ? tiles_[k].box.contains(g.lat_deg, g.lon_deg) : tiles_[k].name == c.tile) break;
    if (k < tiles_.size()) {
      per_tile[k].push_back(c);
      continue;
    }
    char why[160];
    if (c.tile.empty()) std::snprintf(why, sizeof why, "outside every tile (camera at %.7f, %.7f)", g.lat_deg, g.lon_deg);
    else std::snprintf(why, sizeof why, "names tile '%s', which is not among the tiles", c.tile.c_str());
    global_skips_.push_back({{"camera_name", c.name}, {"reason", why}});
  }
  if (o_.shard_index == 0)
    for (const auto& s : global_skips_)
      summary_.skips.push_back({s.value("tile", ""), s.value("camera_name", ""), s["reason"].get<std::string>()});

  ensure_directory(o_.out);
  std::vector<size_t> mine;
  size_t units = 0;
  for (size_t i = 0; i < tiles_.size(); ++i)
    if (int(i % size_t(o_.shard_count)) == o_.shard_index) {
      mine.push_back(i);
      units += 1 + (o_.cameras.empty() ? size_t(o_.per_tile) : per_tile[i].size());
    }
  summary_.tiles = mine.size();
  Progress progress("build", units, o_.progress);
  for (size_t i : mine) build_tile(tiles_[i], per_tile[i], progress);
  progress.finish();
  write_manifest();
  summary_.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return summary_;
}

}  // namespace

BuildSummary run_build(const BuildOptions& o) { return Builder(o).run(); }

}  // namespace skyreg::dataset
