#include "skyreg/io/skyreg_folder.hpp"

#include <algorithm>
#include <filesystem>
#include <map>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/io/image.hpp"

namespace fs = std::filesystem;

namespace skyreg::io {

namespace {
std::vector<SkyRegView> pair_views(const fs::path& npz_dir, const std::vector<fs::path>& image_dirs) {
  std::map<std::string, std::string> images;
  for (const auto& dir : image_dirs) {
    if (!fs::is_directory(dir)) continue;
    for (const auto& e : fs::directory_iterator(dir)) {
      if (e.is_regular_file() && !is_temporary_name(e.path().filename().string()) && is_image_path(e.path().string()))
        images.emplace(e.path().stem().string(), e.path().string());
    }
  }
  std::vector<SkyRegView> views;
  if (!fs::is_directory(npz_dir)) return views;
  for (const auto& e : fs::directory_iterator(npz_dir)) {
    if (!e.is_regular_file() || e.path().extension() != ".npz" || is_temporary_name(e.path().filename().string()))
      continue;  // (a temporary is a write cut short)
    SkyRegView v;
    v.name = e.path().stem().string();
    v.npz_path = e.path().string();
    if (auto it = images.find(v.name); it != images.end()) v.image_path = it->second;
    views.push_back(std::move(v));
  }
  std::sort(views.begin(), views.end(), [](const SkyRegView& a, const SkyRegView& b) { return a.name < b.name; });
  return views;
}
}  // namespace

bool is_skyreg_scene_folder(const std::string& path) { return fs::is_directory(fs::path(path) / "GT_NPZ"); }

SkyRegScene scan_skyreg_scene(const std::string& path) {
  if (!is_skyreg_scene_folder(path)) fail(path, "not a SkyReg scene folder (no GT_NPZ/ inside)");
  const fs::path root(path);
  SkyRegScene s;
  s.root = path;
  s.queries = pair_views(root / "GT_NPZ", {root / "GT_Images", root / "GT_Image"});
  s.references = pair_views(root / "GT_Sat_NPZ", {root / "GT_Sat_Images", root / "GT_Sat_Image"});
  return s;
}

std::vector<SkyRegScene> scan_skyreg_dataset(const std::string& root) {
  if (!fs::is_directory(root)) fail(root, "not a folder");
  std::vector<SkyRegScene> scenes;
  if (is_skyreg_scene_folder(root)) scenes.push_back(scan_skyreg_scene(root));
  for (auto it = fs::recursive_directory_iterator(root); it != fs::recursive_directory_iterator(); ++it) {
    if (!it->is_directory()) continue;
    const std::string name = it->path().filename().string();
    if (name.rfind("GT_", 0) == 0) { it.disable_recursion_pending(); continue; }
    if (is_skyreg_scene_folder(it->path().string())) scenes.push_back(scan_skyreg_scene(it->path().string()));
  }
  std::sort(scenes.begin(), scenes.end(), [](const SkyRegScene& a, const SkyRegScene& b) { return a.root < b.root; });
  return scenes;
}

}  // namespace skyreg::io
