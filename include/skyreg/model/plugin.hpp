#pragma once
// The libtorch half of skyreg as a plugin: libskyreg_torch.so (built from src/model/plugin.cpp)
// holds the network and is opened with dlopen on the first command that needs it. Linking libtorch
// into the CLI itself cost 0.6 s at every start (torch's static initialisers), for every command.
#include <memory>
#include <string>

#include "skyreg/match/homography.hpp"
#include "skyreg/model/checkpoints.hpp"
#include "skyreg/recon/pointmaps.hpp"
#include "skyreg/train/options.hpp"

namespace skyreg::model {

struct TorchPlugin {
  int version = 5;
  const char* build;  // SKYREG_PLUGIN_BUILD: the version, compiler and interface headers it was built with
  RunReport (*run_on_tensors)(const std::string& weights, const std::string& inputs, const std::string& out,
                              const std::string& device);
  void (*set_threads)(int threads);
  // "mast3r" or "torchscript" with the options of the backbone spec (after "name:").
  std::unique_ptr<recon::Backbone> (*make_backbone)(const std::string& name, const std::string& options);
  train::TrainReport (*train)(const train::TrainOptions& options);  // `skyreg train`
  // A learned detector's features (features::detect_learned: "aliked-n16rot", ...).
  match::Features (*detect_features)(const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap);
  std::string (*models_dir)();  // where the learned detectors' weights are looked for
};

}  // namespace skyreg::model

extern "C" const skyreg::model::TorchPlugin* skyreg_torch_plugin();
