#include "skyreg/eval/protocol.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"
#include "skyreg/eval/order_statistics.hpp"
#include "skyreg/geo/distance.hpp"

namespace skyreg::eval {

namespace {
// NumPy's deg2rad / rad2deg multiply by these constants; using the same ones keeps results bitwise close.
constexpr double kDeg2Rad = M_PI / 180.0;
constexpr double kRad2Deg = 180.0 / M_PI;

cv::Mat as_f32_mat(const Raster<double>& r) {
  cv::Mat m(r.rows, r.cols, CV_32F);
  float* p = m.ptr<float>();
  for (size_t i = 0; i < r.size(); ++i) p[i] = float(r.data[i]);
  return m;
}

Raster<double> from_f32_mat(const cv::Mat& m) {
  Raster<double> r(m.rows, m.cols);
  const float* p = m.ptr<float>();
  for (size_t i = 0; i < r.size(); ++i) r.data[i] = p[i];
  return r;
}

cv::Mat resize_linear(const cv::Mat& m, int rows, int cols) {
  cv::Mat out;
  cv::resize(m, out, cv::Size(cols, rows), 0, 0, cv::INTER_LINEAR);
  return out;
}

}  // namespace

namespace {
// Ranks NumPy reads for np.median (one or two middle values) ...
void median_ranks(size_t n, std::vector<size_t>& ranks) {
  if (n % 2 == 0) ranks.push_back(n / 2 - 1);
  ranks.push_back(n / 2);
}
double median_from(size_t n, const double* vals) { return n % 2 ? vals[0] : (vals[0] + vals[1]) / 2.0; }

// ... and for np.percentile(v, q), method 'linear': virtual index (n - 1) * (q / 100) in that order;
// at or past the last index the answer is the last value (numpy's _get_indexes).
struct PercentilePlan {
  size_t prev = 0;
  bool single = true;
  double gamma = 0;
};
PercentilePlan percentile_plan(size_t n, double q) {
  PercentilePlan p;
  const double virt = double(n - 1) * (q / 100.0);
  if (virt >= double(n - 1)) { p.prev = n - 1; return p; }
  if (virt < 0) return p;
  const double prev_f = std::floor(virt);
  p.prev = size_t(prev_f);
  p.gamma = virt - prev_f;
  p.single = false;
  return p;
}
double percentile_from(const PercentilePlan& p, const double* vals) {
  if (p.single) return vals[0];
  const double a = vals[0], b = vals[1], diff = b - a;
  return p.gamma >= 0.5 ? b - diff * (1.0 - p.gamma) : a + diff * p.gamma;  // numpy's _lerp
}
void percentile_ranks(const PercentilePlan& p, std::vector<size_t>& ranks) {
  ranks.push_back(p.prev);
  if (!p.single) ranks.push_back(p.prev + 1);
}

struct MedianP95 {
  double median, p95;
};
MedianP95 median_and_p95(const Buffer<double>& d, const double* range) {
  const size_t n = d.size();
  std::vector<size_t> ranks;
  median_ranks(n, ranks);
  const size_t nm = ranks.size();
  const PercentilePlan p = percentile_plan(n, 95.0);
  percentile_ranks(p, ranks);
  const std::vector<double> v = order_statistics(d.data(), nullptr, n, ranks, range, n);
  return {median_from(n, v.data()), percentile_from(p, v.data() + nm)};
}

double masked_median(const double* v, const uint8_t* mask, size_t n, size_t count, const double* range = nullptr) {
  std::vector<size_t> ranks;
  median_ranks(count, ranks);
  const std::vector<double> vals = order_statistics(v, mask, n, ranks, range, count);
  return median_from(count, vals.data());
}
}  // namespace

double numpy_median(std::vector<double>& v) {
  if (v.empty()) fail("median of an empty set");
  return masked_median(v.data(), nullptr, v.size(), v.size());
}

double numpy_percentile(std::vector<double>& v, double q) {
  if (v.empty()) fail("percentile of an empty set");
  const PercentilePlan p = percentile_plan(v.size(), q);
  std::vector<size_t> ranks;
  percentile_ranks(p, ranks);
  return percentile_from(p, order_statistics(v.data(), nullptr, v.size(), ranks).data());
}

io::LatLonMap resize_prediction(const io::LatLonMap& pred, int rows, int cols) {
  io::LatLonMap out;
  // Invalid pixels as NaN first: a file may hold 0 (or anything) there, which interpolation would
  // blend into its valid neighbours (a half-size map with 0 outside its mask gave a mean error of
  // 11,000 km). A sample that touches one is then NaN and left out, as for a NaN-filled map.
  const bool masked = pred.valid.same_shape(pred.lat);
  const auto known = [&](size_t i) { return !masked || pred.valid.data[i] != 0; };
  Raster<double> lat = pred.lat;
  for (size_t i = 0; i < lat.size(); ++i)
    if (!known(i)) lat.data[i] = std::numeric_limits<double>::quiet_NaN();
  out.lat = from_f32_mat(resize_linear(as_f32_mat(lat), rows, cols));
  Raster<double> s(pred.lon.rows, pred.lon.cols), c(pred.lon.rows, pred.lon.cols);
  for (size_t i = 0; i < pred.lon.size(); ++i) {
    const double r = known(i) ? pred.lon.data[i] * kDeg2Rad : std::numeric_limits<double>::quiet_NaN();
    s.data[i] = std::sin(r);
    c.data[i] = std::cos(r);
  }
  const Raster<double> rs = from_f32_mat(resize_linear(as_f32_mat(s), rows, cols));
  const Raster<double> rc = from_f32_mat(resize_linear(as_f32_mat(c), rows, cols));
  out.lon = Raster<double>(rows, cols);
  for (size_t i = 0; i < out.lon.size(); ++i) out.lon.data[i] = std::atan2(rs.data[i], rc.data[i]) * kRad2Deg;
  cv::Mat mask(pred.valid.rows, pred.valid.cols, CV_8U, const_cast<uint8_t*>(pred.valid.ptr()));
  cv::Mat rmask;
  cv::resize(mask, rmask, cv::Size(cols, rows), 0, 0, cv::INTER_NEAREST);
  out.valid = Raster<uint8_t>(rows, cols);
  for (size_t i = 0; i < out.valid.size(); ++i) out.valid.data[i] = rmask.data[i] != 0;
  return out;
}

namespace {
struct RangeAcc {  // count and lat/lon ranges of one map's selected pixels
  size_t count = 0;
  double lat[2] = {INFINITY, -INFINITY}, lon[2] = {INFINITY, -INFINITY};
  void add(double la, double lo) {
    ++count;
    lat[0] = std::min(lat[0], la);
    lat[1] = std::max(lat[1], la);
    lon[0] = std::min(lon[0], lo);
    lon[1] = std::max(lon[1], lo);
  }
  void merge(const RangeAcc& o) {
    count += o.count;
    lat[0] = std::min(lat[0], o.lat[0]);
    lat[1] = std::max(lat[1], o.lat[1]);
    lon[0] = std::min(lon[0], o.lon[0]);
    lon[1] = std::max(lon[1], o.lon[1]);
  }
  void store(PixelSelection& s) const {
    s.count = count;
    std::copy(lat, lat + 2, s.lat_range);
    std::copy(lon, lon + 2, s.lon_range);
    s.ready = true;
  }
};
}  // namespace

PixelSelection select_valid_pixels(const io::LatLonMap& m) {
  if (!m.valid.same_shape(m.lat) || !m.lon.same_shape(m.lat)) fail("map layers differ in shape");
  PixelSelection s;
  const size_t n = m.lat.size();
  s.mask.resize(n);
  RangeAcc acc;
  for (size_t i = 0; i < n; ++i) {
    const double la = m.lat.data[i], lo = m.lon.data[i];
    s.mask[i] = m.valid.data[i] && std::isfinite(la) && std::isfinite(lo);
    if (s.mask[i]) acc.add(la, lo);
  }
  acc.store(s);
  return s;
}

DenseResult evaluate_dense(const io::LatLonMap& gt, const io::LatLonMap& pred_in, double radius_m, int threads,
                           PixelSelection* gt_sel, PixelSelection* pred_sel) {
  if (!gt.valid.same_shape(gt.lat) || !gt.lon.same_shape(gt.lat)) fail("ground truth maps differ in shape");
  if (!pred_in.valid.same_shape(pred_in.lat) || !pred_in.lon.same_shape(pred_in.lat))
    fail("prediction maps differ in shape");
  if (pred_in.lat.empty()) fail("prediction is empty");
  if (gt.lat.empty()) fail("ground truth is empty");
  DenseResult r;
  r.gt_rows = gt.rows();
  r.gt_cols = gt.cols();
  r.pred_rows = pred_in.rows();
  r.pred_cols = pred_in.cols();
  // Resizing is for a prediction made at another resolution; one turned a quarter (a transposed map,
  // or a photo turned by its EXIF orientation) would be scored against the wrong pixels.
  const double gt_aspect = std::log(double(gt.cols()) / gt.rows()), pred_aspect = std::log(double(pred_in.cols()) / pred_in.rows());
  const std::string sizes = "the prediction is " + std::to_string(pred_in.cols()) + "x" + std::to_string(pred_in.rows()) +
                            " (width x height) and the ground truth " + std::to_string(gt.cols()) + "x" +
                            std::to_string(gt.rows());
  if (std::abs(pred_aspect - gt_aspect) > std::abs(pred_aspect + gt_aspect) + std::log(1.05))  // transposed fits better
    fail(sizes + ": one is portrait, the other landscape, so it is not resized to it (a transposed map, or a turned photo?)");
  // Another resolution keeps the shape, to rounding (a 1920x1080 map at 481x271); a crop or a
  // channels-first array read as an image does not, and stretched it would be scored on wrong pixels.
  if (std::abs(pred_aspect - gt_aspect) > std::log(1.02) + std::log(1 + 1.0 / pred_in.rows() + 1.0 / pred_in.cols()))
    fail(sizes + ": not the same shape at another resolution (a crop, or an array in another layout?), so it is "
         "not resized to it");
  io::LatLonMap resized;
  const bool same = pred_in.lat.same_shape(gt.lat);
  if (!same) resized = resize_prediction(pred_in, gt.rows(), gt.cols());
  const io::LatLonMap& pred = same ? pred_in : resized;

  const size_t n = gt.lat.size();
  const double *glat = gt.lat.ptr(), *glon = gt.lon.ptr(), *plat = pred.lat.ptr(), *plon = pred.lon.ptr();
  const uint8_t *gv = gt.valid.ptr(), *pv = pred.valid.ptr();
  uint8_t* gmask = nullptr;
  uint8_t* pmask = nullptr;
  if (gt_sel) { gt_sel->mask.resize(n); gmask = gt_sel->mask.data(); }
  if (pred_sel && same) { pred_sel->mask.resize(n); pmask = pred_sel->mask.data(); }

  // Each chunk compacts its valid pixels block by block and runs the batched Haversine kernel on
  // them, writing distances in pixel order into its own part (sized for the worst case: one memset
  // is cheaper than a counting pass over four arrays).
  const int T = std::max(1, threads);
  const size_t chunk = (n + size_t(T) - 1) / size_t(T);
  std::vector<Buffer<double>> parts(static_cast<size_t>(T));
  std::vector<double> sum_dlat(static_cast<size_t>(T), 0.0), sum_dlon(sum_dlat), sum_lat(sum_dlat), sum_dist(sum_dlat);
  std::vector<double> range_lo(static_cast<size_t>(T), INFINITY), range_hi(static_cast<size_t>(T), -INFINITY);
  std::vector<RangeAcc> gt_acc(static_cast<size_t>(T)), pred_acc(static_cast<size_t>(T));
  parallel_for_each_index(size_t(T), T, [&](size_t t) {
    constexpr size_t kBlock = 1024;
    double a[kBlock], b[kBlock], c[kBlock], d[kBlock];
    const size_t begin = std::min(n, t * chunk), end = std::min(n, (t + 1) * chunk);
    Buffer<double>& part = parts[t];
    part.resize(end - begin);
    size_t used = 0, k = 0;
    double sdlat = 0, sdlon = 0, slat = 0, lo = INFINITY, hi = -INFINITY, sum = 0;
    auto flush = [&] {
      if (!k) return;
      double* out = part.data() + used;
      geo::haversine_many_m(k, a, b, c, d, out, a[0], radius_m);
      double block_sum = 0;  // per-block sums keep the mean accurate to ~1e-15 like pairwise summation
      for (size_t j = 0; j < k; ++j) {
        block_sum += out[j];
        lo = std::min(lo, out[j]);
        hi = std::max(hi, out[j]);
      }
      sum += block_sum;
      used += k;
      k = 0;
    };
    RangeAcc& ga = gt_acc[t];
    RangeAcc& pa = pred_acc[t];
    for (size_t i = begin; i < end; ++i) {
      const bool gok = gv[i] && std::isfinite(glat[i]) && std::isfinite(glon[i]);
      const bool pok = pv[i] && std::isfinite(plat[i]) && std::isfinite(plon[i]);
      if (gmask) { gmask[i] = gok; if (gok) ga.add(glat[i], glon[i]); }
      if (pmask) { pmask[i] = pok; if (pok) pa.add(plat[i], plon[i]); }
      if (!(gok && pok)) continue;
      a[k] = glat[i]; b[k] = glon[i]; c[k] = plat[i]; d[k] = plon[i];
      double dl = plon[i] - glon[i];
      if (dl >= 180.0 || dl < -180.0) dl = geo::wrap_lon_diff_deg(dl);
      sdlat += plat[i] - glat[i];
      sdlon += dl;
      slat += glat[i];
      if (++k == kBlock) flush();
    }
    flush();
    part.resize(used);
    range_lo[t] = lo;
    range_hi[t] = hi;
    sum_dist[t] = sum;
    sum_dlat[t] = sdlat;
    sum_dlon[t] = sdlon;
    sum_lat[t] = slat;
  });
  RangeAcc g_all, p_all;
  for (int t = 0; t < T; ++t) { g_all.merge(gt_acc[t]); p_all.merge(pred_acc[t]); }
  if (gmask) g_all.store(*gt_sel);
  if (pmask) p_all.store(*pred_sel);
  size_t total = 0;
  for (const auto& p : parts) total += p.size();
  if (total == 0) fail("no overlapping valid pixels between ground truth and prediction (empty overlap)");
  Buffer<double> dist;
  if (T == 1) {
    dist = std::move(parts[0]);
  } else {
    dist.reserve(total);
    for (auto& p : parts) {
      dist.insert(dist.end(), p.begin(), p.end());
      Buffer<double>().swap(p);
    }
  }
  r.num_valid = int64_t(total);
  double range[2] = {*std::min_element(range_lo.begin(), range_lo.end()),
                     *std::max_element(range_hi.begin(), range_hi.end())};
  double dist_sum = 0;
  for (double x : sum_dist) dist_sum += x;
  r.mean_m = dist_sum / double(total);
  r.max_m = range[1];
  const MedianP95 mp = median_and_p95(dist, range);
  r.median_m = mp.median;
  r.p95_m = mp.p95;
  double sdlat = 0, sdlon = 0, slat = 0;
  for (int t = 0; t < T; ++t) { sdlat += sum_dlat[t]; sdlon += sum_dlon[t]; slat += sum_lat[t]; }
  const double m_per_deg = M_PI / 180.0 * radius_m;
  r.bias_north_m = sdlat / double(total) * m_per_deg;
  r.bias_east_m = sdlon / double(total) * m_per_deg * std::cos(slat / double(total) * kDeg2Rad);
  return r;
}

size_t median_point(const io::LatLonMap& m, double& lat, double& lon, const PixelSelection* sel) {
  PixelSelection own;
  if (!sel || !sel->ready || sel->mask.size() != m.lat.size()) {
    own = select_valid_pixels(m);
    sel = &own;
  }
  if (!sel->count) return 0;
  const size_t n = m.lat.size();
  lat = masked_median(m.lat.ptr(), sel->mask.data(), n, sel->count, sel->lat_range);
  if (sel->lon_range[1] - sel->lon_range[0] <= 180) {
    lon = masked_median(m.lon.ptr(), sel->mask.data(), n, sel->count, sel->lon_range);
    return sel->count;
  }
  // Longitudes over 180 degrees apart: a map across the antimeridian (in -180..180) or across the
  // prime meridian (in 0..360), whose raw median lands half the world away. The median is taken
  // where the longitudes lie together: wrapped into whichever of the two ranges spans less.
  std::vector<double> wrapped[2];
  double span[2], range[2][2];
  for (int k = 0; k < 2; ++k) {
    const double lo = k == 0 ? -180.0 : 0.0;
    wrapped[k].resize(n);
    range[k][0] = std::numeric_limits<double>::infinity();
    range[k][1] = -range[k][0];
    for (size_t i = 0; i < n; ++i) {
      double x = m.lon.ptr()[i];
      if (!sel->mask.data()[i]) continue;
      x = std::fmod(x - lo, 360.0);
      x = (x < 0 ? x + 360.0 : x) + lo;
      wrapped[k][i] = x;
      range[k][0] = std::min(range[k][0], x);
      range[k][1] = std::max(range[k][1], x);
    }
    span[k] = range[k][1] - range[k][0];
  }
  const int k = span[1] < span[0] ? 1 : 0;
  lon = masked_median(wrapped[k].data(), sel->mask.data(), n, sel->count, range[k]);
  if (lon > 180) lon -= 360;
  return sel->count;
}

MedianGpsResult evaluate_median_gps(const io::LatLonMap& gt, const io::LatLonMap& pred, double radius_m,
                                    const PixelSelection* gt_sel, const PixelSelection* pred_sel) {
  MedianGpsResult r;
  r.gt_num_valid = int64_t(median_point(gt, r.gt_lat, r.gt_lon, gt_sel));
  if (!r.gt_num_valid) fail("no valid pixels for median GPS in the ground truth");
  r.pred_num_valid = int64_t(median_point(pred, r.pred_lat, r.pred_lon, pred_sel));
  if (!r.pred_num_valid) fail("no valid pixels for median GPS in the prediction");
  r.dist_m = geo::haversine_m(r.gt_lat, r.gt_lon, r.pred_lat, r.pred_lon, radius_m);
  return r;
}

}  // namespace skyreg::eval
