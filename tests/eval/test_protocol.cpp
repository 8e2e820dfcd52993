// The benchmark protocol: NumPy-exact statistics, the reference's resize, and known-answer cases
// whose expected values come from the independent NumPy implementation (tests/reference).
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <nlohmann/json.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/eval/dataset_eval.hpp"
#include "skyreg/eval/protocol.hpp"
#include "skyreg/geo/distance.hpp"
#include "skyreg/io/json.hpp"

using namespace skyreg;
using namespace skyreg::eval;

namespace {
const std::string kCases = std::string(SKYREG_TEST_DATA) + "/eval_cases";

io::LatLonMap grid(int rows, int cols, double lat0, double lon0, double step_deg) {
  io::LatLonMap m;
  m.lat = Raster<double>(rows, cols);
  m.lon = Raster<double>(rows, cols);
  m.valid = Raster<uint8_t>(rows, cols, 1);
  for (int v = 0; v < rows; ++v)
    for (int u = 0; u < cols; ++u) {
      m.lat(v, u) = lat0 + v * step_deg;
      m.lon(v, u) = lon0 + u * step_deg;
    }
  return m;
}
}  // namespace

TEST(NumpyStatistics, MedianAndPercentileMatchNumpy) {
  // Values printed by numpy 1.24: np.median(a), np.percentile(a, 95)
  struct Case { std::vector<double> a; double median, p95; };
  std::vector<double> pow15;
  for (int i = 0; i < 37; ++i) pow15.push_back(std::pow(double(i), 1.5) / 7);
  const Case cases[] = {{{3.0}, 3.0, 3.0},
                        {{2.0, 1.0}, 1.5, 1.95},
                        {{5, 1, 4, 2, 3}, 3.0, 4.8},
                        {{21, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20}, 11.0, 20.0},
                        {pow15, 10.909647481163875, 28.573492860212774}};
  for (const auto& c : cases) {
    std::vector<double> a = c.a, b = c.a;
    EXPECT_DOUBLE_EQ(numpy_median(a), c.median);
    EXPECT_DOUBLE_EQ(numpy_percentile(b, 95), c.p95);
    std::vector<double> lo = c.a, hi = c.a;
    EXPECT_EQ(numpy_percentile(lo, 0), *std::min_element(c.a.begin(), c.a.end()));
    EXPECT_EQ(numpy_percentile(hi, 100), *std::max_element(c.a.begin(), c.a.end()));
  }
  std::vector<double> empty;
  EXPECT_THROW(numpy_median(empty), Error);
}

TEST(Dense, ExactPredictionGivesZeroAndKnownOffsetGivesItsDistance) {
  const io::LatLonMap gt = grid(30, 40, 41.85, -87.66, 1e-5);
  DenseResult r = evaluate_dense(gt, gt);
  EXPECT_EQ(r.median_m, 0.0);
  EXPECT_EQ(r.num_valid, 1200);
  io::LatLonMap shifted = gt;
  const double dlat = 25.0 / geo::kSkyRegEarthRadiusM * 180 / M_PI;  // 25 m north
  for (auto& x : shifted.lat.data) x += dlat;
  r = evaluate_dense(gt, shifted, geo::kSkyRegEarthRadiusM, 2);
  EXPECT_NEAR(r.median_m, 25.0, 1e-6);
  EXPECT_NEAR(r.p95_m, 25.0, 1e-6);
  EXPECT_NEAR(r.bias_north_m, 25.0, 1e-6);
  EXPECT_NEAR(r.bias_east_m, 0.0, 1e-6);
  // Threads change no order statistic, and the mean only in its last bits (summation order).
  const DenseResult r1 = evaluate_dense(gt, shifted, geo::kSkyRegEarthRadiusM, 1);
  EXPECT_EQ(r1.median_m, r.median_m);
  EXPECT_EQ(r1.p95_m, r.p95_m);
  EXPECT_NEAR(r1.mean_m, r.mean_m, 1e-12 * r.mean_m);
}

TEST(Dense, MasksNaNAndEmptyOverlap) {
  io::LatLonMap gt = grid(10, 10, 10, 20, 1e-4), pred = gt;
  for (int u = 0; u < 10; ++u) pred.lat(0, u) = NAN;  // 10 NaN pixels
  pred.valid(1, 1) = 0;
  gt.valid(2, 2) = 0;
  gt.lon(3, 3) = INFINITY;
  EXPECT_EQ(evaluate_dense(gt, pred).num_valid, 100 - 10 - 3);
  for (auto& v : pred.valid.data) v = 0;
  try {
    evaluate_dense(gt, pred);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("empty overlap"), std::string::npos);
  }
  EXPECT_THROW(evaluate_median_gps(gt, pred), Error);
}

TEST(Dense, DatelineDifferencesTakeTheShortWay) {
  io::LatLonMap gt = grid(8, 8, -16.5, 179.9999, 0), pred = gt;
  for (auto& x : pred.lon.data) x = -179.9999;  // 0.0002 deg east across the antimeridian
  const double expected = geo::haversine_m(-16.5, 179.9999, -16.5, -179.9999);
  EXPECT_LT(expected, 30.0);
  EXPECT_NEAR(evaluate_dense(gt, pred).median_m, expected, 1e-9);
  // The resize path averages longitude through sin/cos, so it stays on the dateline too.
  io::LatLonMap small = grid(4, 4, -16.5, 0, 0);
  for (int i = 0; i < 16; ++i) small.lon.data[i] = (i % 2) ? 179.9999 : -179.9999;
  const io::LatLonMap big = resize_prediction(small, 8, 8);
  for (double lon : big.lon.data) EXPECT_GT(std::abs(lon), 179.99);
}

// A scene across the antimeridian: the raw median of its longitudes (half near +180, half near -180)
// lands near 0, 11,000 km away. The median is taken where the longitudes lie together, for a map in
// -180..180 and for one in 0..360 alike; a prediction 15 m north is then 15 m off.
TEST(MedianGps, AMapAcrossTheAntimeridianHasItsMedianThere) {
  io::LatLonMap gt = grid(20, 40, -16.5, 179.9990, 5e-5);  // 179.999 .. 180.00095
  for (auto& x : gt.lon.data)
    if (x > 180) x -= 360;
  for (int v = 0; v < 20; ++v) gt.valid(v, 3) = 0;  // not symmetric: the median is not the middle column's
  io::LatLonMap pred = gt;
  const double dlat = 15.0 / (geo::kSkyRegEarthRadiusM * M_PI / 180);
  for (auto& x : pred.lat.data) x += dlat;
  const MedianGpsResult r = evaluate_median_gps(gt, pred);
  EXPECT_NEAR(r.dist_m, 15.0, 1e-6);
  EXPECT_GT(std::abs(r.gt_lon), 179.99);
  for (auto& x : pred.lon.data)
    if (x < 0) x += 360;  // the prediction in 0..360
  EXPECT_NEAR(evaluate_median_gps(gt, pred).dist_m, 15.0, 1e-6);
  // And one across the prime meridian, written in 0..360.
  io::LatLonMap zero = grid(10, 10, 51.48, 359.9995, 1e-4), shifted = zero;
  for (auto& x : zero.lon.data)
    if (x >= 360) x -= 360;
  for (auto& x : shifted.lat.data) x += dlat;
  for (auto& x : shifted.lon.data)
    if (x >= 360) x -= 360;
  EXPECT_NEAR(evaluate_median_gps(zero, shifted).dist_m, 15.0, 1e-6);
}

TEST(Resize, FollowsOpenCvFloat32AndNearestMask) {
  io::LatLonMap p = grid(4, 6, 40.0, -80.0, 1e-3);
  p.valid(0, 0) = 0;
  const io::LatLonMap r = resize_prediction(p, 8, 12);
  EXPECT_EQ(r.rows(), 8);
  EXPECT_EQ(r.cols(), 12);
  EXPECT_EQ(r.valid(0, 0), 0);  // nearest neighbour keeps the hole, 2x2 pixels of it
  EXPECT_EQ(r.valid(1, 1), 0);
  EXPECT_EQ(r.valid(2, 2), 1);
  // Values are float32-rounded like the reference.
  EXPECT_EQ(r.lat(0, 4), double(float(40.0)));
  EXPECT_NEAR(r.lat(7, 11), 40.003, 1e-5);
  // A sample that touches the invalid pixel is NaN, whatever the file held there: 0 stored in the
  // hole is not blended into its valid neighbours.
  EXPECT_TRUE(std::isnan(r.lat(1, 2)) && std::isnan(r.lon(1, 2)));
  p.lat(0, 0) = p.lon(0, 0) = 0;
  const io::LatLonMap z = resize_prediction(p, 8, 12);
  for (int v = 0; v < 8; ++v)
    for (int u = 0; u < 12; ++u)
      if (std::isfinite(z.lat(v, u))) {
        EXPECT_NEAR(z.lat(v, u), 40.0015, 0.002) << v << "," << u;
        EXPECT_NEAR(z.lon(v, u), -79.9975, 0.003) << v << "," << u;
      }
}

TEST(KnownAnswers, EveryCaseMatchesTheNumpyReference) {
  const auto expected = io::read_json(kCases + "/expected_numpy.json");
  EvalOptions o;
  o.gt = kCases + "/gt";
  o.pred = kCases + "/pred";
  o.progress = false;
  const EvalReport r = run_eval(o);
  ASSERT_EQ(r.total, expected["total"].get<size_t>());
  std::map<std::string, const ImageRow*> rows;
  for (const auto& row : r.rows) rows[row.name] = &row;
  int compared = 0;
  for (const auto& e : expected["per_image"]) {
    const ImageRow& row = *rows.at(e["name"].get<std::string>());
    EXPECT_EQ(row.status(), e["status"].get<std::string>()) << row.name;
    if (e.contains("dense_median_m")) {
      ASSERT_TRUE(row.dense) << row.name;
      EXPECT_NEAR(row.dense->median_m, e["dense_median_m"].get<double>(), 1e-3) << row.name;
      EXPECT_NEAR(row.dense->mean_m, e["dense_mean_m"].get<double>(), 1e-3) << row.name;
      EXPECT_NEAR(row.dense->p95_m, e["dense_p95_m"].get<double>(), 1e-3) << row.name;
      EXPECT_EQ(row.dense->num_valid, e["num_valid"].get<int64_t>()) << row.name;
      ++compared;
    } else {
      EXPECT_FALSE(row.dense) << row.name;
    }
    if (e.contains("median_gps_m")) {
      ASSERT_TRUE(row.median_gps) << row.name;
      EXPECT_NEAR(row.median_gps->dist_m, e["median_gps_m"].get<double>(), 1e-3) << row.name;
    }
  }
  EXPECT_EQ(compared, 9);
  EXPECT_NEAR(r.dense.mean_ge_m, expected["dense"]["mean_ge_m"].get<double>(), 1e-3);
  EXPECT_NEAR(r.median_gps.mean_ge_m, expected["median_gps"]["mean_ge_m"].get<double>(), 1e-3);
  for (size_t i = 0; i < 4; ++i) {
    const std::string k = std::to_string(recall_thresholds_m()[i]);
    EXPECT_DOUBLE_EQ(r.dense.recall[i], expected["dense"]["recall"][k].get<double>());
    EXPECT_DOUBLE_EQ(r.median_gps.recall[i], expected["median_gps"]["recall"][k].get<double>());
  }
  EXPECT_EQ(r.dense.missing, 1u);
  EXPECT_EQ(r.dense.failed, 1u);
  EXPECT_EQ(r.median_gps.failed, 0u);
}

TEST(MedianGps, SelectionsFromTheDensePassGiveTheSameAnswer) {
  io::LatLonMap gt = grid(40, 50, 41.85, -87.66, 1e-5), pred = grid(40, 50, 41.8501, -87.6602, 1.1e-5);
  gt.valid(3, 3) = 0;
  pred.lat(5, 5) = NAN;
  PixelSelection gs, ps;
  evaluate_dense(gt, pred, geo::kSkyRegEarthRadiusM, 2, &gs, &ps);
  ASSERT_TRUE(gs.ready && ps.ready);
  EXPECT_EQ(gs.count, 1999u);
  EXPECT_EQ(ps.count, 1999u);
  const MedianGpsResult a = evaluate_median_gps(gt, pred), b = evaluate_median_gps(gt, pred, geo::kSkyRegEarthRadiusM, &gs, &ps);
  EXPECT_EQ(a.gt_lat, b.gt_lat);
  EXPECT_EQ(a.pred_lon, b.pred_lon);
  EXPECT_EQ(a.dist_m, b.dist_m);
  // A resized prediction hands back no selection of its own (median-GPS uses it at its own size).
  const io::LatLonMap small = grid(20, 25, 41.85, -87.66, 2e-5);
  PixelSelection gs2, ps2;
  evaluate_dense(gt, small, geo::kSkyRegEarthRadiusM, 1, &gs2, &ps2);
  EXPECT_TRUE(gs2.ready);
  EXPECT_FALSE(ps2.ready);
  EXPECT_EQ(evaluate_median_gps(gt, small, geo::kSkyRegEarthRadiusM, &gs2, &ps2).pred_num_valid, 500);
}

// A prediction at another resolution is resized; one turned a quarter is refused, not scored.
TEST(Dense, APredictionTurnedAQuarterIsRefusedNotResized) {
  const io::LatLonMap gt = grid(8, 12, 40.0, -80.0, 1e-4);
  EXPECT_NO_THROW(evaluate_dense(gt, grid(4, 6, 40.0, -80.0, 2e-4)));
  try {
    evaluate_dense(gt, grid(12, 8, 40.0, -80.0, 1e-4));
    FAIL() << "a transposed prediction was scored";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("one is portrait, the other landscape"), std::string::npos) << e.what();
  }
}

TEST(Dense, EmptyGroundTruthIsAnErrorNotACrash) {
  io::LatLonMap empty;
  empty.lat = Raster<double>(0, 4);
  empty.lon = Raster<double>(0, 4);
  empty.valid = Raster<uint8_t>(0, 4);
  const io::LatLonMap pred = grid(4, 4, 10, 10, 1e-4);
  EXPECT_THROW(evaluate_dense(empty, pred), Error);
  EXPECT_THROW(evaluate_median_gps(empty, pred), Error);
}
