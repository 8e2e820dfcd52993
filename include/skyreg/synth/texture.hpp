#pragma once
// Procedural surface colours with structure at several scales (roof materials, facade windows,
// asphalt and markings, lawns, water), so feature matchers have something to match.
#include <cstdint>

#include <Eigen/Core>

#include "skyreg/raycast/scene.hpp"
#include "skyreg/synth/world.hpp"

namespace skyreg::synth {

// Smooth value noise in [0, 1] (deterministic hash of the lattice, cubic fade), and 3 octaves of it.
double value_noise(double x, double y, uint32_t seed);
double fbm(double x, double y, uint32_t seed);

// Linear RGB albedo in [0, 1] of the surface hit.
Eigen::Vector3d surface_albedo(const World& world, const raycast::Hit& hit, uint32_t seed);

}  // namespace skyreg::synth
