#include "skyreg/eval/protocol.hpp"

#include <algorithm>
#include <cmath>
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

double mean_of(const std::vector<double>& v) {
  // Pairwise summation like NumPy's add.reduce, so means agree to the last digits on large arrays.
  struct P {
    static double sum(const double* a, size_t n) {
      if (n <= 128) { double s = 0; for (size_t i = 0; i < n; ++i) s += a[i]; return s; }
      const size_t h = n / 2;
      return sum(a, h) + sum(a + h, n - h);
    }
  };
  return v.empty() ? std::nan("") : P::sum(v.data(), v.size()) / double(v.size());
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
MedianP95 median_and_p95(const std::vector<double>& d) {
  const size_t n = d.size();
  std::vector<size_t> ranks;
  median_ranks(n, ranks);
  const size_t nm = ranks.size();
  const PercentilePlan p = percentile_plan(n, 95.0);
  percentile_ranks(p, ranks);
  const std::vector<double> v = order_statistics(d.data(), nullptr, n, ranks);
  return {median_from(n, v.data()), percentile_from(p, v.data() + nm)};
}

double masked_median(const double* v, const uint8_t* mask, size_t n, size_t count) {
  std::vector<size_t> ranks;
  median_ranks(count, ranks);
  const std::vector<double> vals = order_statistics(v, mask, n, ranks);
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
  out.lat = from_f32_mat(resize_linear(as_f32_mat(pred.lat), rows, cols));
  Raster<double> s(pred.lon.rows, pred.lon.cols), c(pred.lon.rows, pred.lon.cols);
  for (size_t i = 0; i < pred.lon.size(); ++i) {
    const double r = pred.lon.data[i] * kDeg2Rad;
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

DenseResult evaluate_dense(const io::LatLonMap& gt, const io::LatLonMap& pred_in, double radius_m, int threads) {
  if (!gt.valid.same_shape(gt.lat) || !gt.lon.same_shape(gt.lat)) fail("ground truth maps differ in shape");
  if (!pred_in.valid.same_shape(pred_in.lat) || !pred_in.lon.same_shape(pred_in.lat))
    fail("prediction maps differ in shape");
  if (pred_in.lat.empty()) fail("prediction is empty");
  DenseResult r;
  r.gt_rows = gt.rows();
  r.gt_cols = gt.cols();
  r.pred_rows = pred_in.rows();
  r.pred_cols = pred_in.cols();
  io::LatLonMap resized;
  const bool same = pred_in.lat.same_shape(gt.lat);
  if (!same) resized = resize_prediction(pred_in, gt.rows(), gt.cols());
  const io::LatLonMap& pred = same ? pred_in : resized;

  const size_t n = gt.lat.size();
  const double *glat = gt.lat.ptr(), *glon = gt.lon.ptr(), *plat = pred.lat.ptr(), *plon = pred.lon.ptr();
  const uint8_t *gv = gt.valid.ptr(), *pv = pred.valid.ptr();
  auto ok = [&](size_t i) {
    return gv[i] && pv[i] && std::isfinite(glat[i]) && std::isfinite(glon[i]) && std::isfinite(plat[i]) &&
           std::isfinite(plon[i]);
  };

  // Pass 1: valid pixels per chunk, so every chunk writes its distances straight into one array
  // (pixel order, no reallocation). Pass 2: compact each block of valid pixels, then the batched
  // Haversine kernel.
  const int T = std::max(1, threads);
  const size_t chunk = (n + size_t(T) - 1) / size_t(T);
  std::vector<size_t> counts(static_cast<size_t>(T), 0);
  parallel_for_each_index(size_t(T), T, [&](size_t t) {
    size_t c = 0;
    for (size_t i = t * chunk, e = std::min(n, (t + 1) * chunk); i < e; ++i) c += ok(i);
    counts[t] = c;
  });
  size_t total = 0;
  std::vector<size_t> offset(static_cast<size_t>(T), 0);
  for (int t = 0; t < T; ++t) { offset[t] = total; total += counts[t]; }
  if (total == 0) fail("no overlapping valid pixels between ground truth and prediction (empty overlap)");
  std::vector<double> dist(total);
  std::vector<double> sum_dlat(static_cast<size_t>(T), 0.0), sum_dlon(sum_dlat), sum_lat(sum_dlat);
  parallel_for_each_index(size_t(T), T, [&](size_t t) {
    constexpr size_t kBlock = 1024;
    double a[kBlock], b[kBlock], c[kBlock], d[kBlock];
    double* out = dist.data() + offset[t];
    double sdlat = 0, sdlon = 0, slat = 0;
    size_t k = 0;
    auto flush = [&] {
      if (!k) return;
      geo::haversine_many_m(k, a, b, c, d, out, a[0], radius_m);
      out += k;
      k = 0;
    };
    for (size_t i = t * chunk, e = std::min(n, (t + 1) * chunk); i < e; ++i) {
      if (!ok(i)) continue;
      a[k] = glat[i]; b[k] = glon[i]; c[k] = plat[i]; d[k] = plon[i];
      double dl = plon[i] - glon[i];
      if (dl >= 180.0 || dl < -180.0) dl = geo::wrap_lon_diff_deg(dl);
      sdlat += plat[i] - glat[i];
      sdlon += dl;
      slat += glat[i];
      if (++k == kBlock) flush();
    }
    flush();
    sum_dlat[t] = sdlat;
    sum_dlon[t] = sdlon;
    sum_lat[t] = slat;
  });
  r.num_valid = int64_t(total);
  r.mean_m = mean_of(dist);
  r.max_m = *std::max_element(dist.begin(), dist.end());
  const MedianP95 mp = median_and_p95(dist);
  r.median_m = mp.median;
  r.p95_m = mp.p95;
  double sdlat = 0, sdlon = 0, slat = 0;
  for (int t = 0; t < T; ++t) { sdlat += sum_dlat[t]; sdlon += sum_dlon[t]; slat += sum_lat[t]; }
  const double m_per_deg = M_PI / 180.0 * radius_m;
  r.bias_north_m = sdlat / double(total) * m_per_deg;
  r.bias_east_m = sdlon / double(total) * m_per_deg * std::cos(slat / double(total) * kDeg2Rad);
  return r;
}

MedianGpsResult evaluate_median_gps(const io::LatLonMap& gt, const io::LatLonMap& pred, double radius_m) {
  MedianGpsResult r;
  std::vector<uint8_t> mask;
  auto median_point = [&](const io::LatLonMap& m, const char* what, double& lat, double& lon) -> int64_t {
    if (!m.valid.same_shape(m.lat) || !m.lon.same_shape(m.lat)) fail(std::string(what) + " maps differ in shape");
    const size_t n = m.lat.size();
    mask.resize(n);
    size_t count = 0;
    for (size_t i = 0; i < n; ++i) {
      mask[i] = m.valid.data[i] && std::isfinite(m.lat.data[i]) && std::isfinite(m.lon.data[i]);
      count += mask[i];
    }
    if (!count) fail(std::string("no valid pixels for median GPS in the ") + what);
    lat = masked_median(m.lat.ptr(), mask.data(), n, count);
    lon = masked_median(m.lon.ptr(), mask.data(), n, count);
    return int64_t(count);
  };
  r.gt_num_valid = median_point(gt, "ground truth", r.gt_lat, r.gt_lon);
  r.pred_num_valid = median_point(pred, "prediction", r.pred_lat, r.pred_lon);
  r.dist_m = geo::haversine_m(r.gt_lat, r.gt_lon, r.pred_lat, r.pred_lon, radius_m);
  return r;
}

}  // namespace skyreg::eval
