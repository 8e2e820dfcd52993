#pragma once
// Opens libskyreg_torch.so next to the binary on first use (include/skyreg/model/plugin.hpp).
#include "skyreg/model/plugin.hpp"

namespace skyreg::app {

// Throws skyreg::Error when this build has no libtorch plugin or it cannot be opened.
const model::TorchPlugin& torch_plugin();
// Registers "mast3r" and "torchscript" with recon::make_backbone; the plugin opens when one is made.
void register_lazy_torch_backbones();
// --detector aliked-n16 | aliked-n16rot | aliked-t16, run in the plugin.
void register_lazy_torch_detectors();

}  // namespace skyreg::app
