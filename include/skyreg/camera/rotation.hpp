#pragma once
// Rotation conventions. SkyReg frame NPZ files store `rot_euler_xyz_deg`, meaning
// scipy.spatial.transform.Rotation.from_euler("XYZ", angles, degrees=True): intrinsic rotations about
// x, then the new y, then the new z, i.e. R = Rx(a) * Ry(b) * Rz(c). The result maps camera to ECEF.
#include <Eigen/Core>

namespace skyreg::camera {

Eigen::Matrix3d rotation_from_euler_xyz_intrinsic_deg(const Eigen::Vector3d& angles_deg);
// Inverse of the above; angles in (-180, 180], middle angle in [-90, 90].
Eigen::Vector3d euler_xyz_intrinsic_deg_from_rotation(const Eigen::Matrix3d& R);

// A camera's heading, as a drone's EXIF gimbal yaw gives it: degrees clockwise from north, of its
// optical axis plus its image's up direction (level and forward at any pitch; the optical axis
// alone is vertical for a nadir view). `camera_to_enu`'s columns are the camera's axes in ENU.
double view_heading_deg(const Eigen::Matrix3d& camera_to_enu);

// Max |R^T R - I| and |det R - 1|: how far a matrix is from a proper rotation.
double rotation_defect(const Eigen::Matrix3d& R);

}  // namespace skyreg::camera
