#pragma once
// SkyReg scene folders (Landmark/Suburban layout): GT_Images/ (or GT_Image/) + GT_NPZ/ for drone
// queries, GT_Sat_Images/ + GT_Sat_NPZ/ for satellite references, paired by file stem.
#include <string>
#include <vector>

namespace skyreg::io {

struct SkyRegView {
  std::string name;        // file stem, e.g. "frame_000496"
  std::string npz_path;    // annotation (frame NPZ)
  std::string image_path;  // empty when the image is not there
};

struct SkyRegScene {
  std::string root;
  std::vector<SkyRegView> queries;     // GT_Images / GT_NPZ
  std::vector<SkyRegView> references;  // GT_Sat_Images / GT_Sat_NPZ
};

bool is_skyreg_scene_folder(const std::string& path);
// Throws when `path` has no GT_NPZ/ folder.
SkyRegScene scan_skyreg_scene(const std::string& path);
// Every scene folder at or below `root` (a dataset split holds several scenes).
std::vector<SkyRegScene> scan_skyreg_dataset(const std::string& root);

}  // namespace skyreg::io
