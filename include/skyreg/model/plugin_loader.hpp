#pragma once
// Opens libskyreg_torch.so (plugin.hpp) on first use, for the CLI and for programs linked with the
// skyreg libraries: they stay torch-free and still reach the network and the learned detectors.
#include <string>

#include "skyreg/model/plugin.hpp"

namespace skyreg::model {

// The plugin, opened on the first call: $SKYREG_TORCH_PLUGIN if set, else the first of: next to the
// running program (a build tree); <program>/../lib/skyreg/ (an installed skyreg, wherever its prefix
// was moved to); the configured install prefix's lib/skyreg/ (a program of your own linked with an
// installed skyreg); the build tree it was built in. Throws skyreg::Error listing what was tried.
const TorchPlugin& torch_plugin();
// Where torch_plugin() found the plugin, opening it if it is not yet open; or why it found none
// (then `found` is false). For `skyreg --version`.
std::string torch_plugin_location(bool* found = nullptr);
// Registers the backbones "mast3r" and "torchscript" (recon::make_backbone) and the learned
// detectors (match::register_detector) with this program; the plugin opens when one is first used.
void use_torch_plugin();

}  // namespace skyreg::model
