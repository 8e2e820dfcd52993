#pragma once
// The network's entry points that need libtorch (in the plugin), without including torch: running a
// checkpoint on saved tensors, the learned backbones, torch's threads. Checkpoints: checkpoints.hpp.
#include <string>

#include "skyreg/model/checkpoints.hpp"

namespace skyreg::model {

// `skyreg model run`: tensors img1, img2 ((B,3,H,W) normalised to [-1,1]) from `inputs`; writes
// enc1, enc2, view1.{pts3d,conf,desc,desc_conf}, view2.{pts3d_in_other_view,conf,desc,desc_conf}
// (the names of the reference fixture) to `out` as float32 safetensors.
RunReport run_on_tensors(const std::string& weights, const std::string& inputs, const std::string& out,
                         const std::string& device = "cpu");

// Registers with recon::make_backbone:
//   "mast3r:weights=W.safetensors[,device=cpu][,size=N][,threads=N]" the native network (size: the
//     checkpoint's training size when it recorded one, else 512);
//   "torchscript:FILE[,device=cpu][,size=512]" a TorchScript module exported from Python, called as
//     forward(img1, img2) with img1 = reference, img2 = query, each (1,3,H,W) RGB in [-1,1] (H, W
//     multiples of 16, long side `size`), returning (pts3d_1 (1,H,W,3), conf_1 (1,H,W),
//     pts3d_2_in_1 (1,H,W,3), conf_2 (1,H,W)) or a Dict with the keys view1.pts3d, view1.conf,
//     view2.pts3d_in_other_view, view2.conf. Points are in the reference camera's frame.
void register_model_backbones();

// Torch's intra-op threads (0: every core), and the caching CPU allocator (src/model/cpu_allocator.cpp:
// large activations are reused instead of being page-faulted in again). Called by the backbones,
// `model run`, the benchmarks and training.
void set_torch_threads(int threads);
void install_caching_cpu_allocator();

}  // namespace skyreg::model
