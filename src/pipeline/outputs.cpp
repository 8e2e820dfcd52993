#include "skyreg/pipeline/outputs.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <limits>
#include <optional>
#include <Eigen/Core>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/timing.hpp"
#include "skyreg/geo/distance.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/polygons.hpp"

namespace fs = std::filesystem;

namespace skyreg::pipeline {

namespace {
// Every file register writes, the summary last (it is moved into place last).
constexpr const char* kOutputs[] = {"latlon.npz", "latlon.tif", "overlay.png", "mosaic.tif", "footprint.geojson",
                                    "summary.json"};

// Reference pixel of a query pixel's predicted lat/lon/alt on a perspective reference.
std::optional<Eigen::Vector2d> perspective_pixel(const recon::GeoReference& ref, double lat, double lon, double alt) {
  const auto p = ref.camera->project(ref.earth.to_ecef({lat, lon, std::isfinite(alt) ? alt : 0.0}));
  if (!p) return std::nullopt;
  return Eigen::Vector2d(p->x(), p->y());
}

// The mosaic's grid for a perspective reference, which has no affine grid of its own: north-up
// lat/lon (EPSG:4326) over the registered pixels' bounding box, at the median ground distance
// between neighbouring query pixels, at most 4096 pixels a side. Empty when no two neighbours are
// registered.
std::optional<io::GeoRaster> latlon_grid_over(const io::LatLonMap& m) {
  double lat0 = 90, lat1 = -90, lon0 = 180, lon1 = -180;
  std::vector<double> step_m;
  for (int v = 0; v < m.rows(); ++v)
    for (int u = 0; u < m.cols(); ++u) {
      if (!m.valid(v, u)) continue;
      lat0 = std::min(lat0, m.lat(v, u));
      lat1 = std::max(lat1, m.lat(v, u));
      lon0 = std::min(lon0, m.lon(v, u));
      lon1 = std::max(lon1, m.lon(v, u));
      if (v % 4 == 0 && u % 4 == 0 && u + 1 < m.cols() && m.valid(v, u + 1))
        step_m.push_back(geo::haversine_m(m.lat(v, u), m.lon(v, u), m.lat(v, u + 1), m.lon(v, u + 1)));
    }
  if (step_m.empty() || lon1 - lon0 > 10 || lat1 - lat0 > 10) return std::nullopt;  // nothing, or not local
  std::nth_element(step_m.begin(), step_m.begin() + long(step_m.size() / 2), step_m.end());
  const double metres_per_deg = geo::kSkyRegEarthRadiusM * M_PI / 180;
  const double cos_lat = std::max(0.01, std::cos((lat0 + lat1) / 2 * M_PI / 180));
  double d_lat = std::max(step_m[step_m.size() / 2], 0.01) / metres_per_deg;
  d_lat = std::max({d_lat, (lat1 - lat0) / 4096, (lon1 - lon0) * cos_lat / 4096});
  const double d_lon = d_lat / cos_lat;
  io::GeoRaster g;
  g.width = std::max(1, int(std::ceil((lon1 - lon0) / d_lon)) + 1);
  g.height = std::max(1, int(std::ceil((lat1 - lat0) / d_lat)) + 1);
  g.geotransform = {lon0 - d_lon / 2, d_lon, 0, lat1 + d_lat / 2, 0, -d_lat};  // pixel corners, GIS order
  g.has_geotransform = true;
  g.crs_wkt = "EPSG:4326";
  return g;
}

double median_of(std::vector<float>& v) {
  std::nth_element(v.begin(), v.begin() + long(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// 1e-7 degrees is ~1 cm: finer digits are noise (RFC 7946 recommends about 6).
double round7(double deg) { return std::round(deg * 1e7) / 1e7; }

// The file a staged output replaces must be a file (or absent): checked for all of them before the
// registration (prepare_output_folder), so that a folder in the way stops the run before any work.
void check_replaceable(const fs::path& target) {
  std::error_code ec;
  const fs::file_status s = fs::symlink_status(target, ec);
  if (fs::exists(s) && !fs::is_regular_file(s) && !fs::is_symlink(s))
    fail(target.string(), "is in the way (not a file); nothing in the output folder was replaced");
}
}  // namespace

GridImage warp_onto_grid(const cv::Mat& query, const io::LatLonMap& m, const std::vector<double>& gx,
                         const std::vector<double>& gy, const std::vector<double>& rank, int W, int H) {
  const int cols = m.cols(), rows = m.rows();
  if (query.cols != cols || query.rows != rows || gx.size() != size_t(cols) * size_t(rows) || gy.size() != gx.size() ||
      (!rank.empty() && rank.size() != gx.size()))
    fail("warp_onto_grid: the query, its lat/lon map and its grid positions differ in size");
  GridImage out;
  out.bgr = cv::Mat(H, W, CV_8UC3, cv::Scalar(0, 0, 0));
  out.covered = cv::Mat(H, W, CV_8U, cv::Scalar(0));
  if (cols < 2 || rows < 2 || W < 1 || H < 1) return out;
  const auto idx = [cols](int v, int u) { return size_t(v) * size_t(cols) + size_t(u); };
  const auto known = [&](size_t i) { return m.valid.ptr()[i] && std::isfinite(gx[i]) && std::isfinite(gy[i]); };
  // Each block's span: the longest distance between its known corners, in grid pixels (NaN with fewer
  // than three known corners).
  const int qc = cols - 1, qr = rows - 1;
  std::vector<float> span(size_t(qc) * size_t(qr), std::numeric_limits<float>::quiet_NaN());
  std::vector<float> spans;
  for (int v = 0; v < qr; ++v)
    for (int u = 0; u < qc; ++u) {
      const size_t c[4] = {idx(v, u), idx(v, u + 1), idx(v + 1, u + 1), idx(v + 1, u)};
      int n = 0;
      double longest = 0;
      for (int a = 0; a < 4; ++a) {
        if (!known(c[a])) continue;
        ++n;
        for (int b = a + 1; b < 4; ++b)
          if (known(c[b])) longest = std::max(longest, std::hypot(gx[c[a]] - gx[c[b]], gy[c[a]] - gy[c[b]]));
      }
      if (n < 3) continue;
      span[size_t(v) * size_t(qc) + size_t(u)] = float(longest);
      if ((v % 4) == 0 && (u % 4) == 0) spans.push_back(float(longest));
    }
  if (spans.empty()) return out;
  const double smear_px = std::max(2.0, 50.0 * median_of(spans));
  // Where each grid pixel samples the photo, and the rank of what it shows.
  cv::Mat map_x(H, W, CV_32F, cv::Scalar(-1)), map_y(H, W, CV_32F, cv::Scalar(-1));
  cv::Mat top(H, W, CV_32F, cv::Scalar(-std::numeric_limits<float>::infinity()));
  const bool with_rank = !rank.empty();
  const auto draw = [&](size_t a, size_t b, size_t c, int ua, int va, int ub, int vb, int uc, int vc) {
    const double ax = gx[a], ay = gy[a], bx = gx[b], by = gy[b], cx = gx[c], cy = gy[c];
    const double area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
    if (std::abs(area) < 1e-12) return;
    // Clamped as doubles first: a point far off the grid must not overflow an int.
    const auto clamp_px = [](double x, int hi) { return int(std::clamp(x, -1.0, double(hi) + 1)); };
    const int x0 = std::max(0, clamp_px(std::ceil(std::min({ax, bx, cx})), W)),
              x1 = std::min(W - 1, clamp_px(std::floor(std::max({ax, bx, cx})), W));
    const int y0 = std::max(0, clamp_px(std::ceil(std::min({ay, by, cy})), H)),
              y1 = std::min(H - 1, clamp_px(std::floor(std::max({ay, by, cy})), H));
    const double za = with_rank ? rank[a] : 0, zb = with_rank ? rank[b] : 0, zc = with_rank ? rank[c] : 0;
    const bool z_known = with_rank && std::isfinite(za) && std::isfinite(zb) && std::isfinite(zc);
    constexpr float kUnknown = -std::numeric_limits<float>::max();  // below any known rank, above "nothing"
    constexpr double kEdge = -1e-9;  // pixel centres on a shared edge belong to both triangles
    for (int y = y0; y <= y1; ++y)
      for (int x = x0; x <= x1; ++x) {
        const double wa = ((bx - x) * (cy - y) - (by - y) * (cx - x)) / area;
        const double wb = ((cx - x) * (ay - y) - (cy - y) * (ax - x)) / area;
        const double wc = 1 - wa - wb;
        if (wa < kEdge || wb < kEdge || wc < kEdge) continue;
        const float z = z_known ? float(wa * za + wb * zb + wc * zc) : kUnknown;
        float& t = top.at<float>(y, x);
        if (z < t) continue;
        t = z;
        map_x.at<float>(y, x) = float(std::max(0.0, wa * ua + wb * ub + wc * uc));
        map_y.at<float>(y, x) = float(std::max(0.0, wa * va + wb * vb + wc * vc));
        out.covered.at<uint8_t>(y, x) = 255;
      }
  };
  for (int v = 0; v < qr; ++v)
    for (int u = 0; u < qc; ++u) {
      const float s = span[size_t(v) * size_t(qc) + size_t(u)];
      if (!std::isfinite(s) || s > smear_px) continue;
      if (s > 2) {  // an occlusion edge: over 3x the median span of the 3x3 blocks around it
        float around[9];
        int n = 0;
        for (int dv = -1; dv <= 1; ++dv)
          for (int du = -1; du <= 1; ++du) {
            const int vv = v + dv, uu = u + du;
            if (vv < 0 || uu < 0 || vv >= qr || uu >= qc) continue;
            const float t = span[size_t(vv) * size_t(qc) + size_t(uu)];
            if (std::isfinite(t)) around[n++] = t;
          }
        std::nth_element(around, around + n / 2, around + n);
        if (s > 3 * around[n / 2]) continue;
      }
      const size_t i00 = idx(v, u), i01 = idx(v, u + 1), i11 = idx(v + 1, u + 1), i10 = idx(v + 1, u);
      const bool k00 = known(i00), k01 = known(i01), k11 = known(i11), k10 = known(i10);
      if (k00 && k01 && k11) draw(i00, i01, i11, u, v, u + 1, v, u + 1, v + 1);
      if (k00 && k11 && k10) draw(i00, i11, i10, u, v, u + 1, v + 1, u, v + 1);
      if (!k00 && k01 && k11 && k10) draw(i01, i11, i10, u + 1, v, u + 1, v + 1, u, v + 1);
      if (!k11 && k00 && k01 && k10) draw(i00, i01, i10, u, v, u + 1, v, u, v + 1);
    }
  cv::remap(query, out.bgr, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  out.bgr.setTo(cv::Scalar(0, 0, 0), ~out.covered);
  return out;
}

ReferencePlacement place_on_reference(const recon::GeoReference& ref, const io::LatLonMap& m) {
  const size_t n = m.lat.size();
  ReferencePlacement on;
  on.x.assign(n, std::numeric_limits<double>::quiet_NaN());
  on.y = on.x;
  if (ref.grid) {  // one PROJ call for all pixels of a grid in another CRS
    ref.tile_pixels(n, m.lat.ptr(), m.lon.ptr(), on.x.data(), on.y.data());
    on.rank.assign(m.alt.ptr(), m.alt.ptr() + m.alt.size());
    return on;
  }
  on.rank = on.x;
  for (size_t i = 0; i < n; ++i) {
    if (!m.valid.ptr()[i]) continue;
    const double alt = m.alt.empty() ? 0 : m.alt.ptr()[i];
    const auto p = perspective_pixel(ref, m.lat.ptr()[i], m.lon.ptr()[i], alt);
    if (!p) continue;
    on.x[i] = p->x();
    on.y[i] = p->y();
    if (std::isfinite(alt)) on.rank[i] = -(ref.earth.to_ecef({m.lat.ptr()[i], m.lon.ptr()[i], alt}) - ref.camera->center()).norm();
  }
  return on;
}

std::string footprint_geojson(const io::LatLonMap& m, const nlohmann::json& props) {
  cv::Mat valid(m.rows(), m.cols(), CV_8U, const_cast<uint8_t*>(m.valid.ptr()));
  std::vector<std::vector<cv::Point>> contours;
  cv::Mat mask = valid != 0;
  cv::findContours(mask, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  double largest = 0;
  for (const auto& c : contours) largest = std::max(largest, cv::contourArea(c) + double(c.size()));
  nlohmann::json polygons = nlohmann::json::array();
  std::vector<io::Ring> rings;
  std::optional<cv::Point2d> point;  // everything registered on one place (the centre method)
  for (const auto& c : contours) {
    if (cv::contourArea(c) + double(c.size()) < 0.01 * largest) continue;  // a speck
    // Contour points are registered pixels (findContours walks the region's own boundary pixels).
    // They are simplified on the ground, in metres east and north of the first: simplified in the
    // image, a straight image edge became a straight ground edge, though relief bends it (9-15% of
    // an oblique view's pixels fell outside, up to 22 m).
    const double lat0 = m.lat(c[0].y, c[0].x), lon0 = m.lon(c[0].y, c[0].x);
    const double m_per_deg = geo::kSkyRegEarthRadiusM * M_PI / 180, cos_lat = std::cos(lat0 * M_PI / 180);
    std::vector<cv::Point2f> ground(c.size());
    std::vector<float> steps;
    for (size_t k = 0; k < c.size(); ++k) {
      double dlon = m.lon(c[k].y, c[k].x) - lon0;
      dlon -= 360 * std::round(dlon / 360);  // across the antimeridian
      ground[k] = cv::Point2f(float(dlon * cos_lat * m_per_deg), float((m.lat(c[k].y, c[k].x) - lat0) * m_per_deg));
      if (k) steps.push_back(float(cv::norm(ground[k] - ground[k - 1])));
    }
    const double step_m = steps.empty() ? 0.0 : median_of(steps);
    std::vector<cv::Point2f> simple;
    cv::approxPolyDP(ground, simple, std::max(1e-3, 1.5 * step_m), /*closed=*/true);
    if (simple.size() < 3 || std::abs(cv::contourArea(simple)) < 1e-4) {
      if (!point) point = cv::Point2d(lon0, lat0);
      continue;
    }
    io::Ring ring;
    for (const cv::Point2f& g : simple)  // continuous across the antimeridian (past +-180) until written
      ring.push_back({lon0 + g.x / (cos_lat * m_per_deg), lat0 + g.y / m_per_deg});
    rings.push_back(std::move(ring));
  }
  // The outline of an oblique view can cross itself where relief folds it: GEOS makes it the area
  // it encloses, and orients the rings as RFC 7946 asks (exteriors counter-clockwise).
  // A ring wholly past +-180 is wrapped back; one across it keeps its longitudes continuous (past
  // 180), which GIS tools draw in place, where wrapping each vertex would span the globe.
  const auto ring_json = [](const io::Ring& r) {
    double lo = INFINITY, hi = -INFINITY;
    for (const auto& p : r) {
      lo = std::min(lo, p[0]);
      hi = std::max(hi, p[0]);
    }
    const double shift = lo > 180 ? -360 : hi < -180 ? 360 : 0;
    nlohmann::json ring = nlohmann::json::array();
    for (const auto& p : r) ring.push_back({round7(p[0] + shift), round7(p[1])});
    ring.push_back(ring[0]);
    return ring;
  };
  for (const io::Polygon& poly : io::valid_polygons(rings)) {
    nlohmann::json rs = nlohmann::json::array({ring_json(poly.exterior)});
    for (const io::Ring& hole : poly.holes) rs.push_back(ring_json(hole));
    polygons.push_back(std::move(rs));
  }
  nlohmann::json f = {{"type", "Feature"}, {"properties", props}};
  if (polygons.empty() && point)
    f["geometry"] = {{"type", "Point"}, {"coordinates", {round7(point->x), round7(point->y)}}};
  else if (polygons.empty())
    f["geometry"] = nullptr;
  else if (polygons.size() == 1)
    f["geometry"] = {{"type", "Polygon"}, {"coordinates", polygons[0]}};
  else
    f["geometry"] = {{"type", "MultiPolygon"}, {"coordinates", polygons}};
  return nlohmann::json{{"type", "FeatureCollection"}, {"features", {f}}}.dump(1) + "\n";
}

void prepare_output_folder(const std::string& dir) {
  if (dir.empty()) fail("no output folder given (--out is empty)");
  ensure_directory(dir);
  remove_stale_temporaries(dir);
  for (const char* f : kOutputs) check_replaceable(fs::path(dir) / f);
  // Can files be made here? (A read-only folder, or a full or read-only file system.)
  const fs::path probe = fs::path(dir) / temporary_name("probe");
  std::error_code ec;
  fs::create_directory(probe, ec);
  if (ec) fail(dir, "cannot write into the output folder: " + ec.message());
  fs::remove(probe, ec);
}

void remove_outputs(const std::string& dir) {
  std::error_code ec;
  for (const char* f : kOutputs) fs::remove(fs::path(dir) / f, ec);
}

void write_outputs(const RegisterResult& r, const cv::Mat& query, const recon::GeoReference& ref,
                   const std::string& dir) {
  prepare_output_folder(dir);
  const fs::path d(dir);
  const fs::path stage = d / temporary_name("outputs");
  std::error_code ec;
  fs::remove_all(stage, ec);
  ensure_directory(stage.string());
  nlohmann::json summary = r.summary;
  summary["earth"] = ref.earth.name();
  try {
    if (r.ok) {
      const auto t0 = std::chrono::steady_clock::now();
      // The Earth model is stated where the lat/lon came from ECEF on it (a perspective reference's depth);
      // a tile's lat/lon are its grid's, whatever --earth is.
      io::write_latlon_npz((stage / "latlon.npz").string(), r.latlon, true, ref.grid ? nullptr : &ref.earth);
      io::GeoRaster t;
      t.width = r.latlon.cols();
      t.height = r.latlon.rows();
      cv::Mat lat(t.height, t.width, CV_64F, const_cast<double*>(r.latlon.lat.ptr()));
      cv::Mat lon(t.height, t.width, CV_64F, const_cast<double*>(r.latlon.lon.ptr()));
      cv::Mat valid(t.height, t.width, CV_8U, const_cast<uint8_t*>(r.latlon.valid.ptr()));
      cv::Mat valid64, alt(t.height, t.width, CV_64F, cv::Scalar(std::numeric_limits<double>::quiet_NaN()));
      valid.convertTo(valid64, CV_64F);
      if (!r.latlon.alt.empty()) cv::Mat(t.height, t.width, CV_64F, const_cast<double*>(r.latlon.alt.ptr())).copyTo(alt);
      t.bands = {lat, lon, valid64, alt};  // valid stays band 3, as before alt_m was added
      t.band_names = {"lat_deg", "lon_deg", "valid", "alt_m"};
      t.nodata = std::numeric_limits<double>::quiet_NaN();
      t.metadata = {{"SKYREG_EARTH", ref.earth.name()}, {"SKYREG_METHOD", r.summary.value("method", "")}};
      // As latlon.npz states it: the model the lat/lon were computed on, where they came from ECEF.
      if (!ref.grid) t.metadata.emplace_back("SKYREG_LATLON_EARTH", ref.earth.name());
      io::write_geotiff((stage / "latlon.tif").string(), t);
      // The query drawn on the reference's pixels (the overlay, and the mosaic of a tile) and, for a
      // perspective reference, on a lat/lon grid (its mosaic).
      const size_t n = r.latlon.lat.size();
      ReferencePlacement on = place_on_reference(ref, r.latlon);
      std::vector<double>& px = on.x;
      std::vector<double>& py = on.y;
      const GridImage on_ref = warp_onto_grid(query, r.latlon, px, py, on.rank, ref.width(), ref.height());
      // The warped query's brightness in the green channel over a dimmed reference: misalignment shows
      // as green edges that do not sit on the reference's edges.
      cv::Mat overlay = ref.bgr.clone(), q_gray, r_gray;
      cv::cvtColor(on_ref.bgr, q_gray, cv::COLOR_BGR2GRAY);
      cv::cvtColor(ref.bgr, r_gray, cv::COLOR_BGR2GRAY);
      for (int y = 0; y < ref.height(); ++y)
        for (int x = 0; x < ref.width(); ++x)
          if (on_ref.covered.at<uint8_t>(y, x)) {
            const uint8_t g = uint8_t(r_gray.at<uint8_t>(y, x) / 2);
            overlay.at<cv::Vec3b>(y, x) = cv::Vec3b(g, uint8_t(std::min(255, 40 + q_gray.at<uint8_t>(y, x))), g);
          }
      io::write_image((stage / "overlay.png").string(), overlay);
      io::GeoRaster mg;
      GridImage mosaic = on_ref;
      if (ref.grid) {
        mg.width = ref.width();
        mg.height = ref.height();
        mg.geotransform = ref.grid->geotransform;
        mg.has_geotransform = true;
        mg.crs_wkt = ref.grid->crs_wkt;
      } else if (const std::optional<io::GeoRaster> g = latlon_grid_over(r.latlon)) {
        mg = *g;
        for (size_t i = 0; i < n; ++i) {
          const cv::Point2d p = mg.crs_to_pixel_center(r.latlon.lon.ptr()[i], r.latlon.lat.ptr()[i]);
          px[i] = r.latlon.valid.ptr()[i] ? p.x : std::numeric_limits<double>::quiet_NaN();
          py[i] = p.y;
        }
        const std::vector<double> height(r.latlon.alt.ptr(), r.latlon.alt.ptr() + r.latlon.alt.size());
        mosaic = warp_onto_grid(query, r.latlon, px, py, height, mg.width, mg.height);
      } else {  // no lat/lon extent to grid: the mosaic in the reference's pixels, without georeferencing
        mg.width = ref.width();
        mg.height = ref.height();
      }
      std::vector<cv::Mat> ch;
      cv::split(mosaic.bgr, ch);
      mg.bands = {ch[2], ch[1], ch[0], mosaic.covered};
      mg.band_names = {"red", "green", "blue", "covered"};
      io::write_geotiff((stage / "mosaic.tif").string(), mg);
      write_text_atomically((stage / "footprint.geojson").string(),
                            footprint_geojson(r.latlon, {{"method", r.summary.value("method", "")},
                                                         {"earth", ref.earth.name()}}));
      summary["timings"]["outputs_s"] = seconds_since(t0);
    }
    io::write_json((stage / "summary.json").string(), summary);
  } catch (...) {
    fs::remove_all(stage, ec);
    throw;
  }
  // The earlier run's files are moved aside into the stage, then this run's into place, the summary
  // last; if a move fails, this run's files are taken out and the earlier ones put back. A failed
  // registration's maps are none: the earlier run's maps go with the stage, so that none is taken
  // for this run's. (A kill in between leaves no summary.json: an incomplete folder says so.)
  const fs::path previous = stage / "previous";
  ensure_directory(previous.string());
  std::vector<std::string> aside, placed;
  const auto undo = [&] {
    std::error_code e;
    for (const std::string& f : placed) fs::remove(d / f, e);
    for (const std::string& f : aside) fs::rename(previous / f, d / f, e);
    fs::remove_all(stage, e);
  };
  // Each output in `from` to `to`, noted in `done`; a failure undoes everything first.
  const auto move_all = [&](const fs::path& from, const fs::path& to, std::vector<std::string>& done, const char* what) {
    for (const char* f : kOutputs) {
      if (!fs::exists(fs::symlink_status(from / f, ec))) continue;  // a failed registration has its summary only
      fs::rename(from / f, to / f, ec);
      if (ec) {
        const std::string why = ec.message();
        undo();
        fail((d / f).string(), what + why + "; the output folder is as it was");
      }
      done.push_back(f);
    }
  };
  move_all(d, previous, aside, "cannot replace it: ");
  move_all(stage, d, placed, "cannot move into place: ");
  fs::remove_all(stage, ec);
}

}  // namespace skyreg::pipeline
