#include "skyreg/camera/rotation.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

namespace skyreg::camera {

namespace {
constexpr double kDeg = M_PI / 180.0;
}

Eigen::Matrix3d rotation_from_euler_xyz_intrinsic_deg(const Eigen::Vector3d& a) {
  using Eigen::AngleAxisd;
  using Eigen::Vector3d;
  return (AngleAxisd(a.x() * kDeg, Vector3d::UnitX()) * AngleAxisd(a.y() * kDeg, Vector3d::UnitY()) *
          AngleAxisd(a.z() * kDeg, Vector3d::UnitZ()))
      .toRotationMatrix();
}

Eigen::Vector3d euler_xyz_intrinsic_deg_from_rotation(const Eigen::Matrix3d& R) {
  // R = Rx(a) Ry(b) Rz(c): R(0,2) = sin b, R(1,2) = -sin a cos b, R(2,2) = cos a cos b,
  // R(0,1) = -cos b sin c, R(0,0) = cos b cos c.
  const double b = std::asin(std::clamp(R(0, 2), -1.0, 1.0));
  double a, c;
  if (std::abs(R(0, 2)) < 1.0 - 1e-12) {
    a = std::atan2(-R(1, 2), R(2, 2));
    c = std::atan2(-R(0, 1), R(0, 0));
  } else {  // gimbal lock: only a +- c is defined; put it all in a
    a = std::atan2(R(2, 1), R(1, 1));
    c = 0;
  }
  return Eigen::Vector3d(a, b, c) / kDeg;
}

double view_heading_deg(const Eigen::Matrix3d& camera_to_enu) {
  const Eigen::Vector3d d = camera_to_enu.col(2) - camera_to_enu.col(1);  // forward, and the image's up (-y)
  return std::atan2(d.x(), d.y()) / kDeg;
}

double rotation_defect(const Eigen::Matrix3d& R) {
  const double ortho = (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
  return std::max(ortho, std::abs(R.determinant() - 1.0));
}

}  // namespace skyreg::camera
