// What a checkpoint holds, from its safetensors header alone (torch-free: `skyreg model info` and
// the layout check need no libtorch).
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>

#include "skyreg/io/safetensors.hpp"
#include "skyreg/model/runner.hpp"

namespace skyreg::model {

WeightsInfo describe_weights(const std::string& path) {
  const io::SafetensorsReader r(path);
  WeightsInfo w;
  w.config = config_from_metadata(r.metadata(), path);
  std::map<std::string, std::vector<int64_t>> shapes;
  std::set<std::string> dtypes;
  for (const std::string& k : r.keys()) {
    shapes[k] = r.info(k).shape;
    dtypes.insert(io::safetensors_dtype_name(r.info(k).dtype));
  }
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
  w.metadata_json = nlohmann::json(r.metadata()).dump();
  return w;
}

}  // namespace skyreg::model
