#include "torch_plugin.hpp"

#include <dlfcn.h>

#include <filesystem>
#include <mutex>

#include "skyreg/core/error.hpp"
#include "skyreg/features/detector_table.hpp"

namespace skyreg::app {

const model::TorchPlugin& torch_plugin() {
  static const model::TorchPlugin* plugin = nullptr;
  static std::string problem;
  static std::once_flag once;
  std::call_once(once, [] {
    std::error_code ec;
    const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
    std::string tried;
    for (const std::string& path : {ec ? std::string() : (self.parent_path() / "libskyreg_torch.so").string(),
                                    std::string(SKYREG_TORCH_PLUGIN)}) {
      if (path.empty()) continue;
      // RTLD_LOCAL: the plugin keeps its own copies of the skyreg libraries it was linked with.
      void* h = dlopen(path.c_str(), RTLD_NOW | RTLD_LOCAL);
      if (!h) {
        tried += std::string(tried.empty() ? "" : "; ") + dlerror();
        continue;
      }
      using Entry = const model::TorchPlugin* (*)();
      const auto entry = reinterpret_cast<Entry>(dlsym(h, "skyreg_torch_plugin"));
      if (entry && entry()->version == 3) {
        plugin = entry();
        return;
      }
      tried += "; " + path + ": not a skyreg torch plugin of this version";
    }
    problem = "the network needs libskyreg_torch.so (built with libtorch) next to the skyreg binary: " + tried;
  });
  if (!plugin) fail(problem);
  return *plugin;
}

void register_lazy_torch_detectors() {
  features::register_learned_detectors_with([](const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap) {
    return torch_plugin().detect_features(name, bgr, mask, cap);
  });
}

void register_lazy_torch_backbones() {
  for (const char* name : {"mast3r", "torchscript"})
    recon::register_backbone(name, [n = std::string(name)](const std::string& options) {
      return torch_plugin().make_backbone(n, options);
    });
}

}  // namespace skyreg::app
