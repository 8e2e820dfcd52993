// Rotation conventions and the pinhole camera (OpenCV axes, cam2world, pixel centres).
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/camera/rotation.hpp"

using namespace skyreg::camera;

namespace {
Eigen::Matrix3d rx(double d) {
  const double a = d * M_PI / 180, c = std::cos(a), s = std::sin(a);
  return (Eigen::Matrix3d() << 1, 0, 0, 0, c, -s, 0, s, c).finished();
}
Eigen::Matrix3d ry(double d) {
  const double a = d * M_PI / 180, c = std::cos(a), s = std::sin(a);
  return (Eigen::Matrix3d() << c, 0, s, 0, 1, 0, -s, 0, c).finished();
}
Eigen::Matrix3d rz(double d) {
  const double a = d * M_PI / 180, c = std::cos(a), s = std::sin(a);
  return (Eigen::Matrix3d() << c, -s, 0, s, c, 0, 0, 0, 1).finished();
}
}  // namespace

TEST(Rotation, IntrinsicXyzIsRxRyRz) {
  // scipy: Rotation.from_euler("XYZ", [90, 0, 0], degrees=True).as_matrix() == [[1,0,0],[0,0,-1],[0,1,0]]
  const Eigen::Matrix3d r90 = rotation_from_euler_xyz_intrinsic_deg({90, 0, 0});
  EXPECT_NEAR((r90 - (Eigen::Matrix3d() << 1, 0, 0, 0, 0, -1, 0, 1, 0).finished()).norm(), 0, 1e-15);
  const Eigen::Vector3d a(30, -45, 60);
  EXPECT_NEAR((rotation_from_euler_xyz_intrinsic_deg(a) - rx(30) * ry(-45) * rz(60)).norm(), 0, 1e-14);
  // Intrinsic XYZ differs from extrinsic xyz (Rz Ry Rx) for these angles.
  EXPECT_GT((rotation_from_euler_xyz_intrinsic_deg(a) - rz(60) * ry(-45) * rx(30)).norm(), 0.1);
}

TEST(Rotation, EulerRoundTrip) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<double> ang(-179, 179), mid(-89, 89);
  for (int i = 0; i < 1000; ++i) {
    const Eigen::Vector3d a(ang(rng), mid(rng), ang(rng));
    const Eigen::Matrix3d R = rotation_from_euler_xyz_intrinsic_deg(a);
    EXPECT_LT(rotation_defect(R), 1e-12);
    EXPECT_NEAR((euler_xyz_intrinsic_deg_from_rotation(R) - a).norm(), 0, 1e-9);
  }
}

TEST(Pinhole, VerticalFovIntrinsicsFollowSkyRegLib) {
  const PinholeCamera c = PinholeCamera::from_vertical_fov(1920, 1080, 45.0, Eigen::Matrix3d::Identity(),
                                                           Eigen::Vector3d::Zero());
  const double fy = 540.0 / std::tan(22.5 * M_PI / 180);
  EXPECT_DOUBLE_EQ(c.K(1, 1), fy);
  EXPECT_DOUBLE_EQ(c.K(0, 0), fy);
  EXPECT_DOUBLE_EQ(c.K(0, 2), 960.0);  // W/2, as SkyReg_Lib.intrinsics_from_vertical_fov
  EXPECT_DOUBLE_EQ(c.K(1, 2), 540.0);
}

TEST(Pinhole, ProjectUnprojectRoundTripAndAxes) {
  const Eigen::Matrix3d R = rotation_from_euler_xyz_intrinsic_deg({20, -30, 75});
  const PinholeCamera c = PinholeCamera::from_vertical_fov(640, 480, 60, R, {1e6, -4e6, 4.7e6});
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(0, 639), v(0, 479), d(5, 500);
  for (int i = 0; i < 500; ++i) {
    const double uu = u(rng), vv = v(rng), dd = d(rng);
    const Eigen::Vector3d X = c.unproject(uu, vv, dd);
    const auto p = c.project(X);
    ASSERT_TRUE(p.has_value());
    EXPECT_NEAR(p->x(), uu, 1e-6);
    EXPECT_NEAR(p->y(), vv, 1e-6);
    EXPECT_NEAR(c.world_to_camera(X).z(), dd, 1e-6);  // depth is along the optical axis
    EXPECT_NEAR((c.center() + c.ray_direction(uu, vv) * (X - c.center()).norm() - X).norm(), 0, 1e-6);
  }
  // x right, y down, z forward: a point right of and below the axis lands right/below the centre.
  const Eigen::Vector3d right_down = c.camera_to_world({1, 1, 10});
  const auto p = c.project(right_down);
  EXPECT_GT(p->x(), c.K(0, 2));
  EXPECT_GT(p->y(), c.K(1, 2));
  EXPECT_FALSE(c.project(c.camera_to_world({0, 0, -5})).has_value());  // behind
}

TEST(Pinhole, ProblemsAreReported) {
  PinholeCamera c = PinholeCamera::from_vertical_fov(64, 48, 40, Eigen::Matrix3d::Identity(), {0, 0, 0});
  EXPECT_EQ(c.problem(), "");
  PinholeCamera nan_cam = c;
  nan_cam.cam2world(0, 3) = NAN;
  EXPECT_NE(nan_cam.problem().find("NaN"), std::string::npos);
  PinholeCamera bad_rot = c;
  bad_rot.cam2world(0, 0) = 2;
  EXPECT_NE(bad_rot.problem().find("rotation"), std::string::npos);
  PinholeCamera bad_k = c;
  bad_k.K(0, 0) = -1;
  EXPECT_NE(bad_k.problem().find("intrinsics"), std::string::npos);
}
