#include "skyreg/eval/protocol.hpp"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"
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

double numpy_median(std::vector<double>& v) {
  if (v.empty()) fail("median of an empty set");
  const size_t n = v.size(), k = n / 2;
  std::nth_element(v.begin(), v.begin() + k, v.end());
  const double hi = v[k];
  if (n % 2) return hi;
  const double lo = *std::max_element(v.begin(), v.begin() + k);
  return (lo + hi) / 2.0;  // np.mean of the two middle values
}

double numpy_percentile(std::vector<double>& v, double q) {
  if (v.empty()) fail("percentile of an empty set");
  const size_t n = v.size();
  // numpy's 'linear' method: virtual index (n - 1) * (q / 100), computed in that order.
  const double virt = double(n - 1) * (q / 100.0);
  // numpy's _get_indexes: at or past the last index (or below the first) the answer is that element.
  if (virt >= double(n - 1)) return *std::max_element(v.begin(), v.end());
  if (virt < 0) return *std::min_element(v.begin(), v.end());
  const double prev_f = std::floor(virt);
  const size_t prev = size_t(prev_f);
  const double gamma = virt - prev_f;
  std::nth_element(v.begin(), v.begin() + prev, v.end());
  const double a = v[prev];
  const double b = *std::min_element(v.begin() + prev + 1, v.end());
  // numpy's _lerp, including its switch to the upper formula for t >= 0.5.
  const double diff = b - a;
  return gamma >= 0.5 ? b - diff * (1.0 - gamma) : a + diff * gamma;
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

  // Per chunk: distances of valid pixels in pixel order, and the signed lat/lon sums for the bias.
  const int T = std::max(1, threads);
  std::vector<std::vector<double>> parts(static_cast<size_t>(T));
  std::vector<double> sum_dlat(static_cast<size_t>(T), 0.0), sum_dlon(sum_dlat), sum_lat(sum_dlat);
  const size_t chunk = (n + T - 1) / T;
  parallel_for_each_index(size_t(T), T, [&](size_t t) {
    {
      const size_t b = t * chunk, e = std::min(n, b + chunk);
      auto& d = parts[t];
      double sdlat = 0, sdlon = 0, slat = 0;
      for (size_t i = b; i < e; ++i) {
        if (!ok(i)) continue;
        d.push_back(geo::haversine_m(glat[i], glon[i], plat[i], plon[i], radius_m));
        sdlat += plat[i] - glat[i];
        sdlon += geo::wrap_lon_diff_deg(plon[i] - glon[i]);
        slat += glat[i] * kDeg2Rad;
      }
      sum_dlat[t] = sdlat;
      sum_dlon[t] = sdlon;
      sum_lat[t] = slat;
    }
  });
  std::vector<double> dist;
  size_t total = 0;
  for (auto& p : parts) total += p.size();
  if (total == 0)
    fail("no overlapping valid pixels between ground truth and prediction (empty overlap)");
  if (T == 1) dist = std::move(parts[0]);
  else {
    dist.reserve(total);
    for (auto& p : parts) { dist.insert(dist.end(), p.begin(), p.end()); std::vector<double>().swap(p); }
  }
  r.num_valid = int64_t(total);
  r.mean_m = mean_of(dist);
  r.max_m = *std::max_element(dist.begin(), dist.end());
  r.p95_m = numpy_percentile(dist, 95.0);
  r.median_m = numpy_median(dist);
  double sdlat = 0, sdlon = 0, slat = 0;
  for (int t = 0; t < T; ++t) { sdlat += sum_dlat[t]; sdlon += sum_dlon[t]; slat += sum_lat[t]; }
  const double m_per_deg = M_PI / 180.0 * radius_m;
  r.bias_north_m = sdlat / double(total) * m_per_deg;
  r.bias_east_m = sdlon / double(total) * m_per_deg * std::cos(slat / double(total));
  return r;
}

MedianGpsResult evaluate_median_gps(const io::LatLonMap& gt, const io::LatLonMap& pred, double radius_m) {
  MedianGpsResult r;
  std::vector<double> buf;
  auto median_point = [&](const io::LatLonMap& m, const char* what, double& lat, double& lon) -> int64_t {
    if (!m.valid.same_shape(m.lat) || !m.lon.same_shape(m.lat)) fail(std::string(what) + " maps differ in shape");
    buf.clear();
    const size_t n = m.lat.size();
    for (size_t i = 0; i < n; ++i)
      if (m.valid.data[i] && std::isfinite(m.lat.data[i]) && std::isfinite(m.lon.data[i])) buf.push_back(m.lat.data[i]);
    if (buf.empty()) fail(std::string("no valid pixels for median GPS in the ") + what);
    const int64_t count = int64_t(buf.size());
    lat = numpy_median(buf);
    buf.clear();
    for (size_t i = 0; i < n; ++i)
      if (m.valid.data[i] && std::isfinite(m.lat.data[i]) && std::isfinite(m.lon.data[i])) buf.push_back(m.lon.data[i]);
    lon = numpy_median(buf);
    return count;
  };
  r.gt_num_valid = median_point(gt, "ground truth", r.gt_lat, r.gt_lon);
  r.pred_num_valid = median_point(pred, "prediction", r.pred_lat, r.pred_lon);
  r.dist_m = geo::haversine_m(r.gt_lat, r.gt_lon, r.pred_lat, r.pred_lon, radius_m);
  return r;
}

}  // namespace skyreg::eval
