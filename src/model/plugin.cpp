// The entry point of libskyreg_torch.so (see include/skyreg/model/plugin.hpp).
#include "skyreg/model/plugin.hpp"

#include "skyreg/features/learned_detectors.hpp"
#include "skyreg/model/runner.hpp"
#include "skyreg/train/trainer.hpp"

namespace {
std::unique_ptr<skyreg::recon::Backbone> make(const std::string& name, const std::string& options) {
  // This plugin has its own copy of recon's registry: register here, build here.
  skyreg::model::register_model_backbones();
  return skyreg::recon::make_backbone(options.empty() ? name : name + ":" + options);
}
skyreg::train::TrainReport train(const skyreg::train::TrainOptions& o) { return skyreg::train::run_training(o); }
const skyreg::model::TorchPlugin kPlugin{5,      SKYREG_PLUGIN_BUILD, &skyreg::model::run_on_tensors, &skyreg::model::set_torch_threads, &make,
                                         &train, &skyreg::features::detect_learned, &skyreg::features::models_dir};
}  // namespace

extern "C" __attribute__((visibility("default"))) const skyreg::model::TorchPlugin* skyreg_torch_plugin() {
  return &kPlugin;
}
