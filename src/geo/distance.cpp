#include "skyreg/geo/distance.hpp"

#include <GeographicLib/Geodesic.hpp>

#include <algorithm>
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
