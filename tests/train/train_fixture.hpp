#pragma once
// Shared by the training suites: small synthetic benchmarks made on the fly, and the tensors of a
// safetensors checkpoint as doubles for comparisons.
#include <map>
#include <string>
#include <vector>

#include "skyreg/io/safetensors.hpp"
#include "skyreg/synth/generator.hpp"
#include "test_util.hpp"

namespace skyreg::test {

// A `synth` folder of `preset` with 128x96 views and 128-px tiles (one sample per pixel), made once
// per (suite, name) in this process.
inline const std::string& small_synth(const std::string& suite, const std::string& name, const std::string& preset,
                                      int scenes, int views, uint64_t seed) {
  static std::map<std::string, std::string> made;
  const std::string key = suite + "/" + name;
  if (!made.count(key)) {
    synth::SynthOptions o;
    o.preset = preset;
    o.scenes = scenes;
    o.views = views;
    o.seed = seed;
    o.width = 128;
    o.height = 96;
    o.tile_px = 128;
    o.spp_side = 1;
    o.progress = false;
    o.out = temp_path(suite, name);
    synth::run_synth(o);
    made[key] = o.out;
  }
  return made[key];
}

inline std::map<std::string, std::vector<double>> checkpoint_weights(const std::string& path) {
  std::map<std::string, std::vector<double>> w;
  io::SafetensorsReader r(path);
  for (const auto& k : r.keys()) w[k] = r.read(k).to_f64();
  return w;
}

}  // namespace skyreg::test
