#include "skyreg/camera/pinhole.hpp"

#include <Eigen/LU>
#include <cmath>

#include "skyreg/camera/rotation.hpp"

namespace skyreg::camera {

PinholeCamera PinholeCamera::from_vertical_fov(int width, int height, double fov_vertical_deg,
                                               const Eigen::Matrix3d& R, const Eigen::Vector3d& position) {
  PinholeCamera cam;
  cam.width = width;
  cam.height = height;
  const double fy = (height / 2.0) / std::tan(fov_vertical_deg * M_PI / 180.0 / 2.0);
  cam.K << fy, 0, width / 2.0, 0, fy, height / 2.0, 0, 0, 1;
  cam.cam2world.setIdentity();
  cam.cam2world.topLeftCorner<3, 3>() = R;
  cam.cam2world.topRightCorner<3, 1>() = position;
  return cam;
}

Eigen::Vector3d PinholeCamera::world_to_camera(const Eigen::Vector3d& X) const {
  return rotation().transpose() * (X - center());
}

Eigen::Vector3d PinholeCamera::camera_to_world(const Eigen::Vector3d& Xc) const {
  return rotation() * Xc + center();
}

std::optional<Eigen::Vector2d> PinholeCamera::project(const Eigen::Vector3d& X) const {
  const Eigen::Vector3d c = world_to_camera(X);
  if (!(c.z() > 0)) return std::nullopt;
  const Eigen::Vector3d p = K * (c / c.z());
  return Eigen::Vector2d(p.x(), p.y());
}

Eigen::Vector3d PinholeCamera::unproject(double u, double v, double depth) const {
  const Eigen::Vector3d ray = K.inverse() * Eigen::Vector3d(u, v, 1.0);  // z component is 1
  return camera_to_world(ray * depth);
}

Eigen::Vector3d PinholeCamera::ray_direction(double u, double v) const {
  return rotation() * (K.inverse() * Eigen::Vector3d(u, v, 1.0)).normalized();
}

std::string PinholeCamera::problem(double tol) const {
  if (width <= 0 || height <= 0) return "camera size must be positive";
  if (!K.allFinite()) return "intrinsics contain NaN or infinity";
  if (!cam2world.allFinite()) return "cam2world contains NaN or infinity";
  if (!(K(0, 0) > 0 && K(1, 1) > 0) || K(2, 0) != 0 || K(2, 1) != 0 || K(2, 2) != 1)
    return "intrinsics are not an upper-triangular K with positive focal lengths and K[2,2] = 1";
  if (rotation_defect(rotation()) > tol) return "cam2world rotation block is not a rotation";
  const Eigen::RowVector4d last = cam2world.row(3);
  if ((last - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > 1e-9) return "cam2world last row is not 0 0 0 1";
  return "";
}

}  // namespace skyreg::camera
