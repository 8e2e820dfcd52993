#include "skyreg/synth/cameras.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>

#include "skyreg/core/error.hpp"

namespace skyreg::synth {

Eigen::Matrix3d look_along(const Eigen::Vector3d& forward) {
  const Eigen::Vector3d f = forward.normalized();
  Eigen::Vector3d right = f.cross(Eigen::Vector3d::UnitZ());
  if (right.norm() < 1e-9) right = Eigen::Vector3d::UnitX();  // looking straight down: east is right
  right.normalize();
  const Eigen::Vector3d down = f.cross(right);
  Eigen::Matrix3d R;
  R << right, down, f;
  return R;
}

namespace {
Eigen::Vector3d heading_dir(double yaw, double pitch) {  // yaw from north, clockwise; pitch below horizon
  return Eigen::Vector3d(std::cos(pitch) * std::sin(yaw), std::cos(pitch) * std::cos(yaw), -std::sin(pitch));
}

// A point on open ground: the vertical ray from above lands on terrain, not on a roof or a tree.
bool open_ground(const World& w, const raycast::Scene& s, double x, double y, Eigen::Vector3d& p) {
  const raycast::Hit h = s.intersect({x, y, w.max_height_m() + 100}, {0, 0, -1});
  if (!h.hit || material_class(h.material) != kTerrain) return false;
  p = h.point;
  return true;
}
}  // namespace

Pose urban_drone_pose(const World& w, const raycast::Scene& s, std::mt19937_64& rng, double agl_m, double pitch_deg,
                      double margin_m) {
  std::uniform_real_distribution<double> u(0, 1);
  const double half = w.preset().tile_m / 2 - margin_m, pitch = pitch_deg * M_PI / 180;
  for (int attempt = 0; attempt < 500; ++attempt) {
    Eigen::Vector3d target;
    if (!open_ground(w, s, (2 * u(rng) - 1) * half, (2 * u(rng) - 1) * half, target)) continue;
    const Eigen::Vector3d f = heading_dir(u(rng) * 2 * M_PI, pitch);
    const Eigen::Vector3d c = target - f * (agl_m / std::sin(pitch));
    const raycast::Hit h = s.intersect(c, f);  // the principal ray must reach the sampled point
    if (!h.hit || (h.point - target).norm() > 0.5) continue;
    if (s.intersect(c, {0, 0, 1}).hit) continue;  // camera inside a building
    return {c, look_along(f)};
  }
  fail("could not place a drone camera over open ground (the scene is too built-up)");
}

Pose suburban_drone_pose(const World& w, const raycast::Scene& s, std::mt19937_64& rng, double min_pitch_deg) {
  std::uniform_real_distribution<double> u(0, 1);
  const double lo = std::clamp(min_pitch_deg, 30.0, 70.0);
  return urban_drone_pose(w, s, rng, 40 + 110 * u(rng), lo + (70 - lo) * u(rng), 60);
}

Pose satellite_pose(const World& w, std::mt19937_64& rng, double& altitude_m) {
  std::uniform_real_distribution<double> u(0, 1);
  const double r = w.preset().tile_m * 0.15;
  const Eigen::Vector3d anchor((2 * u(rng) - 1) * r, (2 * u(rng) - 1) * r, 0);
  const double el = (50 + 35 * u(rng)) * M_PI / 180, yaw = u(rng) * 2 * M_PI;
  altitude_m = 800 + 1700 * u(rng);
  const Eigen::Vector3d f = heading_dir(yaw, el);
  const Eigen::Vector3d c = anchor - f * (altitude_m / std::sin(el));
  return {c, look_along(f)};
}

}  // namespace skyreg::synth
