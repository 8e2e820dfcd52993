#pragma once
// What the CLI and the pipeline need from the network, without including torch: running a
// checkpoint on saved tensors, describing a checkpoint, and the learned backbones.
#include <cstdint>
#include <string>
#include <vector>

#include "skyreg/model/config.hpp"

namespace skyreg::model {

struct RunReport {
  double load_s = 0, forward_s = 0;
  std::vector<int64_t> shape1, shape2;  // (B,3,H,W) of img1, img2
};
// `skyreg model run`: tensors img1, img2 ((B,3,H,W) normalised to [-1,1]) from `inputs`; writes
// enc1, enc2, view1.{pts3d,conf,desc,desc_conf}, view2.{pts3d_in_other_view,conf,desc,desc_conf}
// (the names of the reference fixture) to `out` as float32 safetensors.
RunReport run_on_tensors(const std::string& weights, const std::string& inputs, const std::string& out,
                         const std::string& device = "cpu");

struct WeightsInfo {
  Mast3rConfig config;
  int64_t parameters = 0;  // of the network (configuration), without the training-only mask token
  int64_t encoder_parameters = 0, decoder_parameters = 0, head_parameters = 0;
  uint64_t file_bytes = 0;
  std::string format;         // "safetensors" or "pytorch"
  std::string stored_dtypes;  // e.g. "F16" or "F32, I64"
  std::string metadata_json;  // every metadata entry
  bool head_from_shapes = false;  // the DPT sizes came from the tensors, not the metadata
};
// A safetensors file or a PyTorch .pth; reads headers only (for a .pth, the pickle); the layout is
// checked strictly (same errors as loading).
WeightsInfo describe_weights(const std::string& path);

struct ConvertOptions {
  std::string dtype = "keep";  // keep, f32, f16, bf16 (float tensors; integer ones are kept)
  std::string model;           // constructor string, for a checkpoint without args.model
  std::string head_overrides;  // e.g. "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]"
};
struct ConvertReport {
  size_t tensors = 0;
  uint64_t bytes = 0;
  std::string model;  // the constructor string written
};
// `skyreg model convert`: a checkpoint (.pth or safetensors) to a safetensors file skyreg loads,
// checked against the layout first; streamed, one tensor in memory at a time; written atomically.
ConvertReport convert_checkpoint(const std::string& in, const std::string& out, const ConvertOptions& o);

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
