#pragma once
// The Earth model is always explicit: SkyReg data use a sphere of radius 6371008.8 m for
// ECEF<->geodetic; WGS84 (GeographicLib) is the other option. Nothing converts without naming one.
#include <memory>
#include <string>

#include <Eigen/Core>

namespace skyreg::geo {

constexpr double kSkyRegEarthRadiusM = 6371008.8;  // mean Earth radius used by SkyReg and its evaluator

struct Geodetic {
  double lat_deg = 0, lon_deg = 0, alt_m = 0;
};

class EarthModel {
 public:
  static EarthModel sphere(double radius_m = kSkyRegEarthRadiusM);
  static EarthModel wgs84();
  // "sphere", "sphere:<radius_m>" or "wgs84"; throws skyreg::Error otherwise.
  static EarthModel parse(const std::string& name);

  bool is_sphere() const { return f_ == 0.0; }
  double equatorial_radius_m() const { return a_; }
  double flattening() const { return f_; }
  std::string name() const;  // parseable by parse()

  Eigen::Vector3d to_ecef(const Geodetic& g) const;
  Geodetic to_geodetic(const Eigen::Vector3d& ecef) const;

  // Whole rasters: n points, arrays of doubles (xyz interleaved as x0 y0 z0 x1 ...). Non-finite
  // inputs give NaN outputs. Runs on `threads` threads.
  void to_ecef(size_t n, const double* lat, const double* lon, const double* alt, double* xyz, int threads = 0) const;
  void to_geodetic(size_t n, const double* xyz, double* lat, double* lon, double* alt, int threads = 0) const;

 private:
  EarthModel(double a, double f);
  double a_, f_;
  std::shared_ptr<const void> impl_;  // GeographicLib::Geocentric, kept out of the header
};

}  // namespace skyreg::geo
