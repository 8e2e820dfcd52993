#pragma once
// Pinhole camera in the OpenCV convention (x right, y down, z forward), pose as camera-to-world 4x4
// (world = ECEF metres for SkyReg). Pixel (u, v) is the centre of column u, row v.
#include <optional>
#include <string>

#include <Eigen/Core>

namespace skyreg::camera {

struct PinholeCamera {
  int width = 0, height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Matrix4d cam2world = Eigen::Matrix4d::Identity();

  // SkyReg frame NPZ intrinsics: fy = (H/2)/tan(fov/2), fx = fy, cx = W/2, cy = H/2.
  static PinholeCamera from_vertical_fov(int width, int height, double fov_vertical_deg,
                                         const Eigen::Matrix3d& cam_to_world_rotation,
                                         const Eigen::Vector3d& position);

  Eigen::Matrix3d rotation() const { return cam2world.topLeftCorner<3, 3>(); }
  Eigen::Vector3d center() const { return cam2world.topRightCorner<3, 1>(); }
  Eigen::Vector3d optical_axis_world() const { return rotation().col(2); }

  Eigen::Vector3d world_to_camera(const Eigen::Vector3d& X) const;
  Eigen::Vector3d camera_to_world(const Eigen::Vector3d& Xc) const;
  // Pixel of a world point; nullopt when the point is not in front of the camera (z <= 0).
  std::optional<Eigen::Vector2d> project(const Eigen::Vector3d& X) const;
  // World point at pixel (u, v) with depth z measured along the optical axis.
  Eigen::Vector3d unproject(double u, double v, double depth) const;
  // Unit ray direction (world) through pixel (u, v).
  Eigen::Vector3d ray_direction(double u, double v) const;

  // Empty string when the camera is usable; otherwise the reason (non-finite values, singular K,
  // a rotation block that is not a rotation, non-positive size).
  std::string problem(double rotation_tolerance = 1e-4) const;
};

}  // namespace skyreg::camera
