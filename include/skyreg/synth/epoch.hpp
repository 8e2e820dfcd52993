#pragma once
// The reference captured at another time than the drone views: another season, or years apart.
// What changes on the ground between two captures of one place, as a satellite or aerial archive
// shows it against today's drone photo: vegetation (leaf-off trees, dry grass), the sun (and so
// every shadow), re-covered roofs, worn or repainted road markings, parked cars, and the imaging
// chain's colour response. Only the reference's appearance changes: the world's geometry, the DSM
// and every ground truth stay the drone's (buildings added or removed are not modelled).
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

namespace skyreg::synth {

struct EpochGap {
  std::string name = "none";
  double vegetation = 0;          // 0: as the drone sees it; 1: leaf-off trees, dry grass, other patches
  double sun_elevation_min_deg = 0, sun_elevation_max_deg = 0;  // both 0: the reference's usual sun
  double roofs_recoloured = 0;    // share of roofs re-covered in another colour and material
  double markings_worn = 0;       // share of road markings and parking lines worn off or repainted
  double ground_weathered = 0;    // paved ground's stains and wear patches drawn afresh: 0 (none) to 1 (all)
  double parked_stays = 1;        // share of the parking lots' cars (or gaps) the drone would also see, of those it keeps
  double colour_response = 0;     // another sensor: colour balance and saturation, 0 (none) to 1
  bool none() const { return name == "none"; }
  nlohmann::json to_json() const;
};

// none (the default: the reference is a capture of the drone's day), season (another season of
// the same year) or years (several years apart). Throws skyreg::Error listing the names.
EpochGap epoch_gap_by_name(const std::string& name);

}  // namespace skyreg::synth
