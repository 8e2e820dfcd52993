#pragma once
// The MASt3R network (CroCo ViT encoder with RoPE2D, two asymmetric cross-attention decoders, DPT
// heads for points + confidence and the MLP local-feature head) in libtorch, written as plain
// functions over a name -> tensor map so the state dict of the reference loads key for key and the
// training module can hand the same tensors to an optimiser. Only this module includes torch.
#include <torch/torch.h>

#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "skyreg/model/config.hpp"

namespace skyreg::model {

struct ViewOutput {      // per view, channels last like the reference
  torch::Tensor pts3d;   // (B,H,W,3); for view 2 these are pts3d_in_other_view
  torch::Tensor conf;    // (B,H,W), undefined without a confidence
  torch::Tensor desc;    // (B,H,W,D), undefined without a descriptor head
  torch::Tensor desc_conf;
};

struct ForwardTimings {  // seconds per stage, both views together
  double encoder = 0, decoder = 0, dpt = 0, local_features = 0;
};

struct PairOutput {
  torch::Tensor enc1, enc2;  // encoder tokens after the encoder norm, (B,N,C)
  ViewOutput view1, view2;
};

class Mast3rNet {
 public:
  // Randomly initialised (CroCo's scheme: xavier linear layers, unit layer norms), on `device`.
  explicit Mast3rNet(const Mast3rConfig& c, torch::Device device = torch::kCPU);
  // A checkpoint: a safetensors file (save(), `skyreg model convert`, tools/convert_checkpoint.py) or a
  // PyTorch .pth as released (configuration from args.model). Configuration from the metadata and the
  // tensor shapes (config_from_checkpoint), strict key and shape matching (the error lists missing,
  // unexpected and mis-shaped tensors); each tensor is copied once, from the file into its parameter.
  static Mast3rNet load(const std::string& path, torch::Device device = torch::kCPU);
  void save(const std::string& path, const std::map<std::string, std::string>& extra_metadata = {}) const;

  const Mast3rConfig& config() const { return config_; }
  // The metadata of the checkpoint it was loaded from (empty for a fresh network).
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  torch::Device device() const { return device_; }
  // Name -> parameter, in state-dict order; the tensors are the ones forward() uses.
  const std::vector<std::pair<std::string, torch::Tensor>>& parameters() const { return params_; }
  std::vector<torch::Tensor> parameter_list() const;
  int64_t parameter_count() const;
  // Replaces parameter values (same names and shapes), e.g. from a checkpoint; throws on mismatch.
  void assign(const std::map<std::string, torch::Tensor>& values, const std::string& source);

  // img1, img2: (B,3,H,W) normalised to [-1,1], H and W multiples of 16 (each view its own size).
  PairOutput forward(const torch::Tensor& img1, const torch::Tensor& img2, ForwardTimings* timings = nullptr) const;

 private:
  struct Uninitialised {};
  Mast3rNet(const Mast3rConfig& c, torch::Device device, Uninitialised);  // for load(): values follow
  const torch::Tensor& w(const std::string& name) const;
  torch::Tensor encode(const torch::Tensor& img, torch::Tensor& pos) const;
  std::vector<torch::Tensor> dpt_inputs(const std::vector<torch::Tensor>& dec, int head) const;
  ViewOutput head(const std::vector<torch::Tensor>& dec, int head, int64_t H, int64_t W, ForwardTimings* t) const;

  Mast3rConfig config_;
  std::map<std::string, std::string> metadata_;
  torch::Device device_;
  std::vector<std::pair<std::string, torch::Tensor>> params_;
  std::map<std::string, size_t> index_;
};


// "cpu" or "cuda[:N]"; a clear error when this libtorch has no CUDA.
torch::Device parse_device(const std::string& name);

}  // namespace skyreg::model
