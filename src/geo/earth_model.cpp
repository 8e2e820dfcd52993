#include "skyreg/geo/earth_model.hpp"

#include <GeographicLib/Constants.hpp>
#include <GeographicLib/Geocentric.hpp>

#include <cmath>
#include <cstdio>
#include <limits>

#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"

namespace skyreg::geo {

namespace {
const GeographicLib::Geocentric& geocentric(const std::shared_ptr<const void>& p) {
  return *static_cast<const GeographicLib::Geocentric*>(p.get());
}
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}  // namespace

EarthModel::EarthModel(double a, double f)
    : a_(a), f_(f), impl_(std::make_shared<GeographicLib::Geocentric>(a, f)) {}

EarthModel EarthModel::sphere(double radius_m) {
  if (!(std::isfinite(radius_m) && radius_m > 0)) fail("earth model: sphere radius must be a positive number");
  return EarthModel(radius_m, 0.0);  // GeographicLib treats f = 0 exactly as a sphere
}

EarthModel EarthModel::wgs84() {
  return EarthModel(GeographicLib::Constants::WGS84_a(), GeographicLib::Constants::WGS84_f());
}

EarthModel EarthModel::parse(const std::string& name) {
  if (name == "wgs84" || name == "WGS84") return wgs84();
  if (name == "sphere") return sphere();
  if (name.rfind("sphere:", 0) == 0) {
    char* end = nullptr;
    const double r = std::strtod(name.c_str() + 7, &end);
    if (end && *end == '\0') return sphere(r);
  }
  fail("unknown earth model '" + name + "' (use sphere, sphere:<radius_m> or wgs84)");
}

std::string EarthModel::name() const {
  if (!is_sphere()) return "wgs84";
  if (a_ == kSkyRegEarthRadiusM) return "sphere";
  char buf[64];
  std::snprintf(buf, sizeof buf, "sphere:%.17g", a_);
  return buf;
}

Eigen::Vector3d EarthModel::to_ecef(const Geodetic& g) const {
  Eigen::Vector3d x;
  geocentric(impl_).Forward(g.lat_deg, g.lon_deg, g.alt_m, x.x(), x.y(), x.z());
  return x;
}

namespace {
// On a sphere geodetic = geocentric latitude: a closed form, 3x faster than the general ellipsoid
// solution (the transfer of every query pixel goes through here). Agrees with GeographicLib to 1e-9 m.
inline void sphere_reverse(double a, double x, double y, double z, double& lat, double& lon, double& h) {
  const double p = std::hypot(x, y);
  lat = std::atan2(z, p) * (180.0 / M_PI);
  lon = std::atan2(y, x) * (180.0 / M_PI);
  h = std::hypot(p, z) - a;
}
}  // namespace

Geodetic EarthModel::to_geodetic(const Eigen::Vector3d& x) const {
  Geodetic g;
  if (f_ == 0.0) sphere_reverse(a_, x.x(), x.y(), x.z(), g.lat_deg, g.lon_deg, g.alt_m);
  else geocentric(impl_).Reverse(x.x(), x.y(), x.z(), g.lat_deg, g.lon_deg, g.alt_m);
  return g;
}

void EarthModel::to_ecef(size_t n, const double* lat, const double* lon, const double* alt, double* xyz,
                         int threads) const {
  const auto& gc = geocentric(impl_);
  parallel_for_chunks(n, threads > 0 ? threads : default_thread_count(), [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) {
      const double h = alt ? alt[i] : 0.0;
      if (std::isfinite(lat[i]) && std::isfinite(lon[i]) && std::isfinite(h))
        gc.Forward(lat[i], lon[i], h, xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]);
      else
        xyz[3 * i] = xyz[3 * i + 1] = xyz[3 * i + 2] = kNaN;
    }
  });
}

void EarthModel::to_geodetic(size_t n, const double* xyz, double* lat, double* lon, double* alt, int threads) const {
  const auto& gc = geocentric(impl_);
  parallel_for_chunks(n, threads > 0 ? threads : default_thread_count(), [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) {
      const double* p = xyz + 3 * i;
      double la = kNaN, lo = kNaN, h = kNaN;
      if (std::isfinite(p[0]) && std::isfinite(p[1]) && std::isfinite(p[2])) {
        if (f_ == 0.0) sphere_reverse(a_, p[0], p[1], p[2], la, lo, h);
        else gc.Reverse(p[0], p[1], p[2], la, lo, h);
      }
      lat[i] = la;
      lon[i] = lo;
      if (alt) alt[i] = h;
    }
  });
}

}  // namespace skyreg::geo
