#pragma once
// Checkpoints without torch: describing and converting them (the model_config library), and what
// running one reports. runner.hpp adds what needs libtorch.
#include <cstdint>
#include <string>
#include <vector>

#include "skyreg/model/config.hpp"

namespace skyreg::model {

struct RunReport {
  double load_s = 0, forward_s = 0;
  std::vector<int64_t> shape1, shape2;  // (B,3,H,W) of img1, img2
};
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

}  // namespace skyreg::model
