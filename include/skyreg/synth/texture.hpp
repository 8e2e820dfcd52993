#pragma once
// Procedural surface colours with structure at several scales (roof materials, facade windows,
// asphalt and markings, lawns, water), so feature matchers have something to match.
#include <cstdint>

#include <Eigen/Core>

#include "skyreg/raycast/scene.hpp"
#include "skyreg/synth/epoch.hpp"
#include "skyreg/synth/world.hpp"

namespace skyreg::synth {

// Smooth value noise in [0, 1] (deterministic hash of the lattice, cubic fade), and 3 octaves of it.
double value_noise(double x, double y, uint32_t seed);
double fbm(double x, double y, uint32_t seed);

// Share of vehicle cells unchanged between two captures: on roads, and in parking lots.
constexpr double kTrafficStays = 0.0, kParkedStays = 0.5;

// Linear RGB albedo in [0, 1] of the surface hit, as seen by capture `capture` (0: the fixed world;
// other captures differ from it and from each other in their vehicles only), at an epoch `gap` away
// from the drone's (none: the same; see epoch.hpp).
Eigen::Vector3d surface_albedo(const World& world, const raycast::Hit& hit, uint32_t seed, uint32_t capture = 0,
                               const EpochGap& gap = EpochGap());

}  // namespace skyreg::synth
