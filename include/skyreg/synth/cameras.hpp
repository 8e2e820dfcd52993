#pragma once
// Camera placement by protocol, in the world's ENU frame (x east, y north, z up).
#include <random>

#include <Eigen/Core>

#include "skyreg/raycast/scene.hpp"
#include "skyreg/synth/world.hpp"

namespace skyreg::synth {

struct Pose {
  Eigen::Vector3d center;     // ENU metres
  Eigen::Matrix3d cam_to_enu; // columns: camera x (right), y (down), z (forward) in ENU
};

// OpenCV camera axes looking along `forward` with no roll (x stays horizontal).
Eigen::Matrix3d look_along(const Eigen::Vector3d& forward);

// The paper's urban protocol: the principal ray hits open ground at a point sampled inside the tile
// (away from its border by `margin_m`), from `agl_m` above that point at `pitch_deg` below the
// horizon, with a random heading. Retries until the principal ray reaches the ground unobstructed.
Pose urban_drone_pose(const World& w, const raycast::Scene& s, std::mt19937_64& rng, double agl_m = 100,
                      double pitch_deg = 45, double margin_m = 80);
// Suburban drone views: altitude 40-150 m, pitch 30-70 deg (at least `min_pitch_deg`, so a view
// with a wide vertical field stays below the horizon), random heading.
Pose suburban_drone_pose(const World& w, const raycast::Scene& s, std::mt19937_64& rng, double min_pitch_deg = 30);
// Perspective satellite views: 800-2500 m above an anchor near the scene centre, 50-85 deg elevation.
Pose satellite_pose(const World& w, std::mt19937_64& rng, double& altitude_m);

}  // namespace skyreg::synth
