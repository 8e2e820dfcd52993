#include "skyreg/model/plugin_loader.hpp"

#include <dlfcn.h>

#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <vector>

#include "skyreg/core/error.hpp"
#include "skyreg/features/detector_table.hpp"

namespace skyreg::model {

namespace {
namespace fs = std::filesystem;

struct Opened {
  const TorchPlugin* plugin = nullptr;
  std::string path;     // the file it came from
  std::string problem;  // why none opened
};

std::string& given_plugin() {  // use_torch_plugin's
  static std::string path;
  return path;
}

std::vector<std::string> candidates() {
  // One the user names is the only one: another found instead would hide the mistake.
  if (const char* env = std::getenv("SKYREG_TORCH_PLUGIN"); env && *env) return {env};
  std::vector<std::string> paths;
  if (!given_plugin().empty()) paths.push_back(given_plugin());  // before guesses from the program's folder
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    paths.push_back((self.parent_path() / "libskyreg_torch.so").string());
    // SKYREG_PLUGIN_FROM_BIN: the installed plugin folder relative to the installed binary's.
    paths.push_back((self.parent_path() / SKYREG_PLUGIN_FROM_BIN / "libskyreg_torch.so").lexically_normal().string());
  }
  return paths;
}

const Opened& opened() {
  static Opened o;
  static std::once_flag once;
  std::call_once(once, [] {
    std::string tried;
    std::vector<std::string> seen;
    for (const std::string& path : candidates()) {
      bool repeated = false;
      for (const std::string& s : seen) repeated = repeated || s == path;
      if (repeated) continue;
      seen.push_back(path);
      std::error_code ec;
      if (!fs::exists(path, ec)) {
        tried += (tried.empty() ? "" : "; ") + path + ": absent";
        continue;
      }
      // RTLD_LOCAL: the plugin keeps its own copies of the skyreg libraries it was linked with. By its
      // full path: a bare name would be looked for on the library path, not where it was found.
      void* h = dlopen(fs::absolute(path, ec).c_str(), RTLD_NOW | RTLD_LOCAL);
      if (!h) {
        tried += std::string(tried.empty() ? "" : "; ") + dlerror();
        continue;
      }
      using Entry = const TorchPlugin* (*)();
      const auto entry = reinterpret_cast<Entry>(dlsym(h, "skyreg_torch_plugin"));
      // The same interface, built by the same compiler from the same headers (std::string, cv::Mat and
      // skyreg's structs cross between the two): a plugin of another build is not opened.
      if (entry && entry()->version == 5 && std::string(entry()->build) == SKYREG_PLUGIN_BUILD) {
        o.plugin = entry();
        o.path = fs::weakly_canonical(path, ec).string();
        if (ec) o.path = path;
        return;
      }
      tried += (tried.empty() ? "" : "; ") + path + ": not the skyreg torch plugin of this build" +
               (entry && entry()->version == 5 ? std::string(" (it is of ") + entry()->build + ", this is " + SKYREG_PLUGIN_BUILD + ")" : "");
      dlclose(h);  // not left for the next candidate's libraries to bind to
    }
    o.problem = "the network needs libskyreg_torch.so (built with libtorch; set SKYREG_TORCH_PLUGIN to it): " + tried;
  });
  return o;
}
}  // namespace

const TorchPlugin& torch_plugin() {
  const Opened& o = opened();
  if (!o.plugin) fail(o.problem);
  return *o.plugin;
}

std::string torch_plugin_location(bool* found) {
  const Opened& o = opened();
  if (found) *found = o.plugin != nullptr;
  return o.plugin ? o.path : o.problem;
}

void use_torch_plugin(const std::string& plugin) {
  given_plugin() = plugin;
  features::register_learned_detectors_with([](const std::string& name, const cv::Mat& bgr, const cv::Mat& mask, int cap) {
    return torch_plugin().detect_features(name, bgr, mask, cap);
  });
  for (const char* name : {"mast3r", "torchscript"})
    recon::register_backbone(name, [n = std::string(name)](const std::string& options) {
      return torch_plugin().make_backbone(n, options);
    });
}

}  // namespace skyreg::model
