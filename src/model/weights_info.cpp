// What a checkpoint holds, and its conversion to safetensors, from headers alone (torch-free:
// `skyreg model info|convert` and the layout check need no libtorch).
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>

#include "skyreg/core/error.hpp"
#include "skyreg/io/checkpoint.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/model/checkpoints.hpp"

namespace skyreg::model {

WeightsInfo describe_weights(const std::string& path) {
  const io::CheckpointReader r(path);
  WeightsInfo w;
  const auto shapes = r.shapes();
  w.config = config_from_checkpoint(r.metadata(), shapes, path);
  w.head_from_shapes = w.config.constructor_string() != config_from_metadata(r.metadata(), path).constructor_string();
  std::set<std::string> dtypes;
  for (const std::string& k : r.keys()) dtypes.insert(io::safetensors_dtype_name(r.info(k).dtype));
  check_weights_layout(w.config, shapes, path);
  for (const std::string& d : dtypes) w.stored_dtypes += (w.stored_dtypes.empty() ? "" : ", ") + d;
  w.parameters = parameter_count(w.config);
  for (const ParameterSpec& p : parameter_specs(w.config)) {
    if (p.name == "mask_token") continue;
    int64_t n = 1;
    for (const int64_t d : p.shape) n *= d;
    if (p.name.rfind("downstream_head", 0) == 0) w.head_parameters += n;
    else if (p.name.rfind("dec", 0) == 0) w.decoder_parameters += n;
    else w.encoder_parameters += n;
  }
  w.file_bytes = std::filesystem::file_size(path);
  w.format = r.format();
  w.metadata_json = nlohmann::json(r.metadata()).dump();
  return w;
}

ConvertReport convert_checkpoint(const std::string& in, const std::string& out, const ConvertOptions& o) {
  std::error_code ec;
  if (std::filesystem::equivalent(in, out, ec))
    fail(out, "is the checkpoint being converted: write the safetensors file to another name");
  const io::CheckpointReader r(in);
  std::map<std::string, std::string> meta = r.metadata();
  meta.erase("format");
  if (!o.model.empty()) meta["model"] = o.model;
  if (!o.head_overrides.empty()) meta["head_overrides"] = o.head_overrides;
  const auto shapes = r.shapes();
  const Mast3rConfig c = config_from_checkpoint(meta, shapes, in);
  check_weights_layout(c, shapes, in);
  // Head sizes read from the tensors are written out, so the file reads the same without their help.
  const Mast3rConfig stated = config_from_metadata(meta, in);
  if (stated.constructor_string() != c.constructor_string()) {
    const auto& L = c.dpt_layer_dims;
    meta["head_overrides"] = "feature_dim=" + std::to_string(c.dpt_feature_dim) + ",last_dim=" +
                             std::to_string(c.dpt_last_dim) + ",layer_dims=[" + std::to_string(L[0]) + "," +
                             std::to_string(L[1]) + "," + std::to_string(L[2]) + "," + std::to_string(L[3]) + "]";
  }
  meta["converted_from"] = std::filesystem::path(in).filename().string();

  io::DType target = io::DType::F32;
  if (o.dtype == "f16") target = io::DType::F16;
  else if (o.dtype == "bf16") target = io::DType::BF16;
  else if (o.dtype != "f32" && o.dtype != "keep") fail("--dtype " + o.dtype + ": keep, f32, f16 or bf16");
  std::vector<io::TensorSpec> specs;
  for (const std::string& k : r.keys()) {
    const io::CheckpointTensor& t = r.info(k);
    const bool cast = o.dtype != "keep" && io::dtype_is_float(t.dtype);
    specs.push_back({k, cast ? target : t.dtype, t.shape});
  }
  ConvertReport rep;
  io::write_safetensors_streamed(out, specs, meta, [&](size_t i, uint8_t* dst) {
    const io::CheckpointTensor& t = r.info(specs[i].name);
    if (t.dtype == specs[i].dtype) {
      r.read_into(specs[i].name, dst);
    } else {
      const io::NdArray a = r.read(specs[i].name).as_float(specs[i].dtype);
      std::copy(a.bytes.begin(), a.bytes.end(), dst);
    }
    rep.bytes += io::CheckpointTensor{specs[i].dtype, specs[i].shape}.bytes();
  });
  rep.tensors = specs.size();
  rep.model = meta["model"];
  return rep;
}

}  // namespace skyreg::model
