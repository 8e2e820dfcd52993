#pragma once
// Local East-North-Up frames anchored at a geodetic origin, on an explicit EarthModel.
#include <Eigen/Core>

#include "skyreg/geo/earth_model.hpp"

namespace skyreg::geo {

class EnuFrame {
 public:
  EnuFrame(const Geodetic& origin, const EarthModel& earth);

  const Geodetic& origin() const { return origin_; }
  const Eigen::Vector3d& origin_ecef() const { return origin_ecef_; }
  // Columns are the East, North, Up unit vectors in ECEF: ecef = origin_ecef + R * enu.
  const Eigen::Matrix3d& enu_to_ecef_rotation() const { return R_; }

  Eigen::Vector3d ecef_to_enu(const Eigen::Vector3d& ecef) const;
  Eigen::Vector3d enu_to_ecef(const Eigen::Vector3d& enu) const;
  Eigen::Vector3d geodetic_to_enu(const Geodetic& g) const;
  Geodetic enu_to_geodetic(const Eigen::Vector3d& enu) const;

 private:
  Geodetic origin_;
  EarthModel earth_;
  Eigen::Vector3d origin_ecef_;
  Eigen::Matrix3d R_;
};

}  // namespace skyreg::geo
