#include "skyreg/synth/epoch.hpp"

#include "skyreg/core/error.hpp"

namespace skyreg::synth {

nlohmann::json EpochGap::to_json() const {
  return {{"name", name},
          {"vegetation", vegetation},
          {"sun_elevation_deg", {sun_elevation_min_deg, sun_elevation_max_deg}},
          {"roofs_recoloured", roofs_recoloured},
          {"markings_worn", markings_worn},
          {"ground_weathered", ground_weathered},
          {"parked_stays", parked_stays},
          {"colour_response", colour_response}};
}

// The levels are set in docs/notes/epoch_gap.md: SIFT homography's R@20 on urban falls from the
// same-epoch level to about the real cross-epoch one (RoMa's 25.69% on real Urban in the paper).
EpochGap epoch_gap_by_name(const std::string& name) {
  EpochGap g;
  g.name = name;
  if (name == "none") return g;
  if (name == "season") {  // a winter archive against a summer flight
    g.vegetation = 1;
    g.sun_elevation_min_deg = 25, g.sun_elevation_max_deg = 42;  // a lower sun: longer shadows
    g.roofs_recoloured = 0.05;
    g.markings_worn = 0.15;
    g.ground_weathered = 0.35;  // wet and dry patches, winter's stains
    g.parked_stays = 0.3;
    g.colour_response = 0.5;
    return g;
  }
  if (name == "years") {  // an archive years old, in some other season
    g.vegetation = 0.8;
    g.sun_elevation_min_deg = 22, g.sun_elevation_max_deg = 60;
    g.roofs_recoloured = 0.4;
    g.markings_worn = 0.5;
    g.ground_weathered = 0.7;  // patched asphalt, stains come and go
    g.parked_stays = 0.1;
    g.colour_response = 1;
    return g;
  }
  fail("unknown epoch gap '" + name + "' (use none, season or years)");
}

}  // namespace skyreg::synth
