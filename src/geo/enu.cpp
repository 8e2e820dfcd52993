#include "skyreg/geo/enu.hpp"

#include <cmath>

namespace skyreg::geo {

EnuFrame::EnuFrame(const Geodetic& origin, const EarthModel& earth)
    : origin_(origin), earth_(earth), origin_ecef_(earth.to_ecef(origin)) {
  // The ENU axes depend only on the geodetic latitude/longitude of the origin (the ellipsoid normal),
  // so this closed form is exact for both models; GeographicLib::LocalCartesian uses the same matrix.
  const double phi = origin.lat_deg * M_PI / 180.0, lam = origin.lon_deg * M_PI / 180.0;
  const double sp = std::sin(phi), cp = std::cos(phi), sl = std::sin(lam), cl = std::cos(lam);
  R_ << -sl, -sp * cl, cp * cl,
         cl, -sp * sl, cp * sl,
        0.0,       cp,      sp;
}

Eigen::Vector3d EnuFrame::ecef_to_enu(const Eigen::Vector3d& ecef) const {
  return R_.transpose() * (ecef - origin_ecef_);
}
Eigen::Vector3d EnuFrame::enu_to_ecef(const Eigen::Vector3d& enu) const { return origin_ecef_ + R_ * enu; }
Eigen::Vector3d EnuFrame::geodetic_to_enu(const Geodetic& g) const { return ecef_to_enu(earth_.to_ecef(g)); }
Geodetic EnuFrame::enu_to_geodetic(const Eigen::Vector3d& enu) const { return earth_.to_geodetic(enu_to_ecef(enu)); }

}  // namespace skyreg::geo
