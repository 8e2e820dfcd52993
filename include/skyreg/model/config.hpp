#pragma once
// The MASt3R / DUSt3R network configuration, read from the reference implementation's constructor
// string (as stored in checkpoints, e.g. "AsymmetricMASt3R(enc_depth=24, dec_depth=12, ...)") and
// optional overrides. Torch-free, so the CLI, the fuzzers and tools can parse configurations cheaply.
#include <array>
#include <cstdint>
#include <limits>
#include <map>
#include <string>
#include <vector>

namespace skyreg::model {

// The reference's (mode, vmin, vmax) post-processing triples.
struct RegressionMode {
  std::string mode = "exp";
  double vmin = -std::numeric_limits<double>::infinity();
  double vmax = std::numeric_limits<double>::infinity();
};

struct Mast3rConfig {
  std::string arch = "AsymmetricMASt3R";  // or AsymmetricCroCo3DStereo (DUSt3R: no descriptor head)
  int patch_size = 16;
  int enc_embed_dim = 768, enc_depth = 12, enc_num_heads = 12;
  int dec_embed_dim = 512, dec_depth = 8, dec_num_heads = 16;
  double mlp_ratio = 4.0;
  double rope_freq = 100.0;  // pos_embed 'RoPE<freq>'
  std::string head_type = "catmlp+dpt";  // catmlp+dpt (MASt3R) or dpt (DUSt3R)
  std::string output_mode = "pts3d+desc24";
  int desc_dim = 24;         // from output_mode; 0 without a descriptor head
  RegressionMode depth_mode{"exp"}, conf_mode{"exp", 1.0}, desc_conf_mode{"exp", 0.0};
  bool has_conf = true;      // conf_mode is not None
  bool two_confs = true;     // a separate descriptor confidence
  std::string desc_mode = "norm";
  // DPT head sizes (the reference's defaults; checkpoints may override them).
  int dpt_feature_dim = 256, dpt_last_dim = 128;
  std::array<int, 4> dpt_layer_dims{96, 192, 384, 768};
  std::array<int, 2> img_size{224, 224};  // training size; informative only (RoPE has no fixed grid)
  bool landscape_only = true;

  std::array<int, 4> dpt_hooks() const { return {0, dec_depth * 2 / 4, dec_depth * 3 / 4, dec_depth}; }
  int dpt_out_channels() const { return 3 + (has_conf ? 1 : 0); }
  int local_feature_channels() const { return desc_dim + (two_confs ? 1 : 0); }
  // "AsymmetricMASt3R(enc_depth=..., ...)" equivalent of this configuration (round-trips through parse).
  std::string constructor_string() const;
  // Throws skyreg::Error when sizes are inconsistent (heads not dividing dims, odd head dims for RoPE...).
  void validate() const;
};

// Parses the constructor string; `overrides` is "key=value,key=value" (e.g. a checkpoint's
// head_overrides "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]") applied after it.
// Unknown architectures, keys or values give a skyreg::Error naming them.
Mast3rConfig parse_mast3r_config(const std::string& constructor, const std::string& overrides = "");

// The configuration of a checkpoint from its safetensors metadata: `model` (constructor string),
// optional `head_overrides`, and optional `config` (JSON object of the same keys, applied last).
Mast3rConfig config_from_metadata(const std::map<std::string, std::string>& metadata, const std::string& path);

// The configuration of a checkpoint from its metadata and tensor shapes: config_from_metadata(), with
// the DPT head sizes (feature_dim, last_dim, layer_dims) read from the tensors when the metadata gives
// no head_overrides or config (the reference's constructor string cannot express them).
Mast3rConfig config_from_checkpoint(const std::map<std::string, std::string>& metadata,
                                    const std::map<std::string, std::vector<int64_t>>& shapes, const std::string& path);

// Named presets: "official" (MASt3R ViT-Large encoder 24x1024, ViT-Base decoder 12x768) and "tiny"
// (the shape of the reference fixture: 2x32 encoder, 10x32 decoder, small DPT).
Mast3rConfig preset_config(const std::string& name);

struct ParameterSpec {
  std::string name;
  std::vector<int64_t> shape;
};
// Every tensor of the reference state dict for `c`. Aliases (the DPT's scratch.layer_rn.K, which
// the reference stores a second time under that name) are not listed; see parameter_aliases().
std::vector<ParameterSpec> parameter_specs(const Mast3rConfig& c);
std::map<std::string, std::string> parameter_aliases(const Mast3rConfig& c);  // alias -> canonical name
int64_t parameter_count(const Mast3rConfig& c);  // the network's, without the training-only mask token
// Strict matching of a checkpoint's tensor names and shapes; the error lists missing, unexpected and
// mis-shaped tensors (the first few of each, with counts).
void check_weights_layout(const Mast3rConfig& c, const std::map<std::string, std::vector<int64_t>>& shapes,
                          const std::string& source);

}  // namespace skyreg::model
