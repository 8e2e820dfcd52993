#pragma once
// Distances on the Earth: Haversine exactly as the SkyReg benchmark defines it, and Karney's
// geodesic (GeographicLib) for any EarthModel.
#include <cstddef>

#include "skyreg/geo/earth_model.hpp"

namespace skyreg::geo {

// 2 R asin(min(1, sqrt(sin^2(dphi/2) + cos phi1 cos phi2 sin^2(dlambda/2)))), angles in degrees.
double haversine_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg,
                   double radius_m = kSkyRegEarthRadiusM);

// Element-wise over n pairs; out[i] = haversine_m(...).
void haversine_m(size_t n, const double* lat1, const double* lon1, const double* lat2, const double* lon2,
                 double* out, double radius_m = kSkyRegEarthRadiusM);

// The same Haversine distance for many pairs, as the benchmark evaluates millions per image. Pairs
// whose differences are small (under ~2 km, the usual case) take short Taylor series around a
// per-call reference latitude instead of five libm calls each; the series are truncated far below
// double rounding, so results agree with haversine_m() to ~1e-15 relative (tested). Other pairs use
// the exact formula. `ref_lat_deg` should be near the latitudes (e.g. the first one).
void haversine_many_m(size_t n, const double* lat1, const double* lon1, const double* lat2, const double* lon2,
                      double* out, double ref_lat_deg, double radius_m = kSkyRegEarthRadiusM);

struct GeodesicResult {
  double distance_m = 0, azimuth1_deg = 0, azimuth2_deg = 0;
};
// Inverse geodesic problem (Karney 2013) on the given model.
GeodesicResult geodesic_inverse(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg,
                                const EarthModel& earth);
double geodesic_distance_m(double lat1_deg, double lon1_deg, double lat2_deg, double lon2_deg,
                           const EarthModel& earth);

// Longitude difference wrapped to [-180, 180).
double wrap_lon_diff_deg(double d);

}  // namespace skyreg::geo
