#pragma once
// The SkyReg benchmark protocol for one image, numerically identical to the public reference
// evaluator (evaluate_georegistration.py / evaluate_geolocalization.py):
//  - dense: Haversine distance over pixels valid in both maps; GE = median (also mean, p95, max);
//    a prediction of another size is first resized to the GT size like the reference (OpenCV, float32).
//  - median-GPS: median lat and median lon of each map over its own valid pixels (no resizing);
//    GE = Haversine distance between the two points.
#include <cstdint>
#include <vector>

#include "skyreg/geo/earth_model.hpp"
#include "skyreg/io/skyreg_formats.hpp"

namespace skyreg::eval {

struct DenseResult {
  int64_t num_valid = 0;
  double median_m = 0, mean_m = 0, p95_m = 0, max_m = 0;
  double bias_north_m = 0, bias_east_m = 0;  // mean signed error, local metric approximation
  int gt_rows = 0, gt_cols = 0, pred_rows = 0, pred_cols = 0;
};

struct MedianGpsResult {
  double gt_lat = 0, gt_lon = 0, pred_lat = 0, pred_lon = 0;
  int64_t gt_num_valid = 0, pred_num_valid = 0;
  double dist_m = 0;
};

// The pixels a map contributes to the median-GPS protocol (valid, finite lat and lon) and their ranges.
struct PixelSelection {
  Buffer<uint8_t> mask;
  size_t count = 0;
  double lat_range[2] = {0, 0}, lon_range[2] = {0, 0};
  bool ready = false;
};
PixelSelection select_valid_pixels(const io::LatLonMap& m);

// Throws skyreg::Error("no overlapping valid pixels ...") when nothing overlaps. The dense pass can
// hand back both maps' selections for evaluate_median_gps, saving it a pass over each map (the
// prediction's only when it did not need resizing; `pred_sel->ready` says).
DenseResult evaluate_dense(const io::LatLonMap& gt, const io::LatLonMap& pred,
                           double radius_m = geo::kSkyRegEarthRadiusM, int threads = 1,
                           PixelSelection* gt_sel = nullptr, PixelSelection* pred_sel = nullptr);
// The median-GPS point of one map: median lat and median lon over `sel` (computed when null or not
// ready). Returns the number of pixels used; 0 (lat/lon untouched) when the map has none.
size_t median_point(const io::LatLonMap& m, double& lat, double& lon, const PixelSelection* sel = nullptr);

// Throws when either map has no valid pixel. Selections that are not ready are computed here.
MedianGpsResult evaluate_median_gps(const io::LatLonMap& gt, const io::LatLonMap& pred,
                                    double radius_m = geo::kSkyRegEarthRadiusM, const PixelSelection* gt_sel = nullptr,
                                    const PixelSelection* pred_sel = nullptr);

// The reference's resize of a prediction to (rows, cols): lat bilinear in float32, lon through
// bilinear sin/cos (dateline-safe), mask nearest-neighbour (OpenCV INTER_LINEAR / INTER_NEAREST).
io::LatLonMap resize_prediction(const io::LatLonMap& pred, int rows, int cols);

// NumPy-exact order statistics (these reorder `v`): np.median and np.percentile(v, q) ('linear').
double numpy_median(std::vector<double>& v);
double numpy_percentile(std::vector<double>& v, double q);

}  // namespace skyreg::eval
