#pragma once
// Opens libskyreg_torch.so (plugin.hpp) on first use, for the CLI and for programs linked with the
// skyreg libraries: they stay torch-free and still reach the network and the learned detectors.
#include <string>

#include "skyreg/model/plugin.hpp"

// A program of one's own built against the installed package gets the installed plugin's path
// here (skyregConfig.cmake defines it on skyreg::torch_loader, for wherever the prefix now is).
#ifndef SKYREG_INSTALLED_TORCH_PLUGIN
#define SKYREG_INSTALLED_TORCH_PLUGIN ""
#endif

namespace skyreg::model {

// Registers the backbones "mast3r" and "torchscript" (recon::make_backbone) and the learned
// detectors (match::register_detector) with this program; the plugin opens when one is first used.
// The plugin is $SKYREG_TORCH_PLUGIN if set, else the first that opens of: `plugin` (by default the
// installed package's, in a program of one's own); libskyreg_torch.so next to the running program (a
// build tree); <program>/../lib/skyreg/ (an installed skyreg, wherever its prefix was moved to).
// Only a plugin of the same build opens. Call it before the first use: the plugin opens once.
void use_torch_plugin(const std::string& plugin = SKYREG_INSTALLED_TORCH_PLUGIN);
// The plugin, opened on the first call (looked for as above). Throws skyreg::Error listing what was
// tried.
const TorchPlugin& torch_plugin();
// Where torch_plugin() found the plugin, opening it if it is not yet open; or why it found none
// (then `found` is false). For `skyreg --version`.
std::string torch_plugin_location(bool* found = nullptr);

}  // namespace skyreg::model
