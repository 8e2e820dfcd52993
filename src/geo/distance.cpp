#include "skyreg/geo/distance.hpp"

#include <GeographicLib/Geodesic.hpp>

#include <algorithm>
#include <cstdint>
#include <cmath>

namespace skyreg::geo {

namespace {
constexpr double kDegToRad = M_PI / 180.0;
}

double haversine_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg, double radius_m) {
  // Same operation order as the reference evaluator (radians first, then differences) so the
  // float64 results agree to the last bits, not only to within a tolerance.
  const double lat1 = lat1_deg * kDegToRad, lon1 = lon1_deg * kDegToRad;
  const double lat2 = lat2_deg * kDegToRad, lon2 = lon2_deg * kDegToRad;
  const double s_phi = std::sin((lat2 - lat1) / 2), s_lmb = std::sin((lon2 - lon1) / 2);
  const double a = s_phi * s_phi + std::cos(lat1) * std::cos(lat2) * s_lmb * s_lmb;
  return 2 * radius_m * std::asin(std::min(1.0, std::sqrt(a)));
}

void haversine_m(size_t n, const double* lat1, const double* lon1, const double* lat2, const double* lon2,
                 double* out, double radius_m) {
  for (size_t i = 0; i < n; ++i) out[i] = haversine_m(lat1[i], lon1[i], lat2[i], lon2[i], radius_m);
}

namespace {
// |x| < kSeriesLimit keeps every truncated term below 1e-19 relative.
constexpr double kSeriesLimit = 0.02;
constexpr double kNearPole = M_PI / 2 - 1e-3;
// Horner forms with constant coefficients (no divisions: they would dominate the kernel).
inline double sin_series(double x) {
  const double x2 = x * x;
  return x * (1 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 * (1.0 / 362880)))));
}
inline double cos_series(double x) {
  const double x2 = x * x;
  return 1 + x2 * (-1.0 / 2 + x2 * (1.0 / 24 + x2 * (-1.0 / 720 + x2 * (1.0 / 40320 + x2 * (-1.0 / 3628800)))));
}
inline double asin_series(double y) {
  const double y2 = y * y;
  return y * (1 + y2 * (1.0 / 6 + y2 * (3.0 / 40 + y2 * (5.0 / 112 + y2 * (35.0 / 1152 + y2 * (63.0 / 2816))))));
}
}  // namespace

// Compiled twice, for x86-64-v3 (AVX2 + FMA: 4 lanes) and the baseline, and picked at load time.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
__attribute__((target_clones("arch=x86-64-v3", "default")))
#endif
void haversine_many_m(size_t n, const double* __restrict lat1, const double* __restrict lon1,
                      const double* __restrict lat2, const double* __restrict lon2, double* __restrict out,
                      double ref_lat_deg, double radius_m) {
  const double ref = ref_lat_deg * kDegToRad, s0 = std::sin(ref), c0 = std::cos(ref);
  // Branch-free series for every pair (this loop vectorises) ...
  for (size_t i = 0; i < n; ++i) {
    const double p1 = lat1[i] * kDegToRad, p2 = lat2[i] * kDegToRad;
    const double h = (p2 - p1) / 2, l = (lon2[i] * kDegToRad - lon1[i] * kDegToRad) / 2, d = p1 - ref;
    const double sh = sin_series(h), sl = sin_series(l);
    const double sd = sin_series(d), cd = cos_series(d);
    const double cos1 = c0 * cd - s0 * sd, sin1 = s0 * cd + c0 * sd;
    const double cos2 = cos1 * (1 - 2 * sh * sh) - sin1 * (2 * sh * cos_series(h));  // cos(p1 + 2h)
    out[i] = 2 * radius_m * asin_series(std::sqrt(sh * sh + cos1 * cos2 * sl * sl));
  }
  // ... then the exact formula wherever a difference was too large for the series.
  const double max_series_m = 2 * radius_m * std::asin(kSeriesLimit);
  for (size_t i = 0; i < n; ++i) {
    const double p1 = lat1[i] * kDegToRad, p2 = lat2[i] * kDegToRad;
    const double h = (p2 - p1) / 2, l = (lon2[i] * kDegToRad - lon1[i] * kDegToRad) / 2, d = p1 - ref;
    // Within ~0.06 deg of a pole cos(lat) cancels in the angle-sum form: exact formula there too.
    if (!(std::abs(h) < kSeriesLimit && std::abs(l) < kSeriesLimit && std::abs(d) < kSeriesLimit &&
          out[i] < max_series_m && std::abs(p1) < kNearPole))
      out[i] = haversine_m(lat1[i], lon1[i], lat2[i], lon2[i], radius_m);
  }
}

GeodesicResult geodesic_inverse(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg,
                                const EarthModel& earth) {
  const GeographicLib::Geodesic g(earth.equatorial_radius_m(), earth.flattening());
  GeodesicResult r;
  g.Inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg, r.distance_m, r.azimuth1_deg, r.azimuth2_deg);
  return r;
}

double geodesic_distance_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg,
                           const EarthModel& earth) {
  return geodesic_inverse(lat1_deg, lon1_deg, lat2_deg, lon2_deg, earth).distance_m;
}

double wrap_lon_diff_deg(double d) {
  // Python's ((d + 180) % 360) - 180: the modulo takes the sign of the divisor.
  double m = std::fmod(d + 180.0, 360.0);
  if (m < 0) m += 360.0;
  return m - 180.0;
}

}  // namespace skyreg::geo
