// skyreg intrinsics: the focal length a camera-frame point map implies.
#include <cmath>
#include <cstdio>
#include <algorithm>
#include <filesystem>
#include <functional>
#include <memory>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/recon/focal.hpp"

namespace skyreg::app {

namespace {
struct IntrinsicsCli {
  std::string pointmap, key, mode = "robust", conf;
  std::vector<double> pp;
};

// The point map: the named array, else 'pts3d', else the first (H, W, 3) or (1, H, W, 3) array.
// Its confidences: the array `conf_key` ("none": no confidences), else the point map's name with
// "pts3d..." replaced by "conf" (pts3d -> conf, view2.pts3d_in_other_view -> view2.conf,
// query_pts3d -> query_conf) when the file has it, of shape (H, W) or (1, H, W).
io::NdArray load_pointmap(const std::string& path, const std::string& key, std::string& used, const std::string& conf_key,
                          std::vector<float>& conf, std::string& conf_used) {
  std::vector<std::string> keys;
  std::function<io::NdArray(const std::string&)> read;
  std::function<std::vector<int64_t>(const std::string&)> shape;
  std::unique_ptr<io::NpzReader> npz;
  std::unique_ptr<io::SafetensorsReader> st;
  if (std::filesystem::path(path).extension() == ".safetensors") {
    st = std::make_unique<io::SafetensorsReader>(path);
    keys = st->keys();
    read = [&](const std::string& k) { return st->read(k); };
    shape = [&](const std::string& k) { return st->info(k).shape; };
  } else {
    npz = std::make_unique<io::NpzReader>(path);
    keys = npz->keys();
    read = [&](const std::string& k) { return npz->read(k); };
    shape = [&](const std::string& k) { return npz->header(k).shape; };
  }
  auto is_map = [&](const std::string& k) {
    const auto s = shape(k);
    return (s.size() == 3 && s[2] == 3) || (s.size() == 4 && s[0] == 1 && s[3] == 3);
  };
  if (!key.empty()) {
    if (std::find(keys.begin(), keys.end(), key) == keys.end()) fail(path, "no array '" + key + "'");
    if (!is_map(key)) fail(path, "'" + key + "' is not an (H, W, 3) point map");
    used = key;
  } else {
    for (const auto& k : keys)
      if ((k == "pts3d" || used.empty()) && is_map(k)) used = k;
    if (used.empty()) fail(path, "no (H, W, 3) point map inside (give --key)");
  }
  io::NdArray a = read(used);
  const int64_t H = a.shape[a.ndim() - 3], W = a.shape[a.ndim() - 2];
  const auto is_conf = [&](const std::string& k) {
    const auto s = shape(k);
    return (s.size() == 2 && s[0] == H && s[1] == W) || (s.size() == 3 && s[0] == 1 && s[1] == H && s[2] == W);
  };
  if (conf_key == "none") return a;
  if (!conf_key.empty()) {
    if (std::find(keys.begin(), keys.end(), conf_key) == keys.end()) fail(path, "no array '" + conf_key + "'");
    if (!is_conf(conf_key))
      fail(path, "'" + conf_key + "' is not an (H, W) confidence map of the point map's " + std::to_string(W) + "x" +
                     std::to_string(H));
    conf_used = conf_key;
  } else if (const size_t at = used.find("pts3d"); at != std::string::npos) {
    const std::string guess = used.substr(0, at) + "conf";
    if (std::find(keys.begin(), keys.end(), guess) != keys.end() && is_conf(guess)) conf_used = guess;
  }
  if (!conf_used.empty()) conf = read(conf_used).to_f32();
  return a;
}

int run_intrinsics(const IntrinsicsCli& c) {
  if (!c.conf.empty() && c.conf != "none" && c.mode != "robust")
    fail("--conf is for --mode robust (the " + c.mode + " estimate has no confidences)");
  std::string used, conf_used;
  std::vector<float> conf;
  const io::NdArray a = load_pointmap(c.pointmap, c.key, used, c.conf, conf, conf_used);
  const int H = int(a.shape[a.ndim() - 3]), W = int(a.shape[a.ndim() - 2]);
  const std::vector<float> pts = a.to_f32();
  // Only the robust estimate weighs by confidence: the reference (DUSt3R's
  // estimate_focal_knowing_depth) and the vote median have none.
  const recon::PointMapView p{W, H, pts.data(), nullptr}, weighted_p{W, H, pts.data(), conf.empty() ? nullptr : conf.data()};
  const std::string weighted = conf_used.empty() ? "" : ", weighted by '" + conf_used + "'";
  if (!c.pp.empty() && c.pp.size() != 2) fail("--pp takes two numbers: cx cy");
  const Eigen::Vector2d pp = c.pp.size() == 2 ? Eigen::Vector2d(c.pp[0], c.pp[1]) : Eigen::Vector2d(W / 2.0, H / 2.0);
  // A camera-frame point map looks down +z (OpenCV). Mirrored through the camera (-P) it projects to
  // the same pixels, so the estimators alone would give a focal for it.
  size_t finite = 0, behind = 0;
  for (size_t i = 0; i + 2 < pts.size(); i += 3)
    if (std::isfinite(pts[i]) && std::isfinite(pts[i + 1]) && std::isfinite(pts[i + 2])) {
      ++finite;
      behind += !(pts[i + 2] > 0);
    }
  if (finite && behind * 2 > finite)
    fail(c.pointmap, std::to_string(behind) + " of its " + std::to_string(finite) + " points are behind the camera "
                     "(z <= 0): not a point map in the camera's frame (x right, y down, z forward)");
  // The reference estimators return whatever their arithmetic gives: NaN for no usable point, 0 for
  // points all behind the camera. Neither is a focal length.
  const auto checked = [&](double f) {
    if (!(std::isfinite(f) && f > 0))
      fail(c.pointmap, "no focal length fits the point map (" + std::string(std::isfinite(f) ? "the estimate is " +
                       std::to_string(f) : "no finite point in front of the camera") + ")");
    return f;
  };
  if (c.mode == "weiszfeld") {
    std::printf("%s[%s] %dx%d: focal %.4f px (weiszfeld, the reference estimator)\n", c.pointmap.c_str(), used.c_str(),
                W, H, checked(recon::focal_weiszfeld(p, pp)));
  } else if (c.mode == "median") {
    std::printf("%s[%s] %dx%d: focal %.4f px (median of votes)\n", c.pointmap.c_str(), used.c_str(), W, H,
                checked(recon::focal_median(p, pp)));
  } else if (c.mode == "robust") {
    const recon::FocalEstimate e = recon::focal_robust(weighted_p, pp);
    std::printf("%s[%s] %dx%d: focal %.4f px (robust: %zu of %zu sampled pixels inliers, median residual %.3f px%s)\n",
                c.pointmap.c_str(), used.c_str(), W, H, e.focal, e.inliers, e.used, e.residual_px, weighted.c_str());
  } else {
    fail("--mode must be weiszfeld, median or robust, got '" + c.mode + "'");
  }
  return 0;
}
}  // namespace

void add_intrinsics_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<IntrinsicsCli>();
  CLI::App* s = app.add_subcommand("intrinsics", "Focal length implied by a camera-frame point map");
  s->add_option("--pointmap", c->pointmap, "NPZ or safetensors holding an (H, W, 3) point map")->required();
  s->add_option("--key", c->key, "array name (default: pts3d, else the first (H, W, 3) array)");
  s->add_option("--mode", c->mode, "robust (default), weiszfeld (the reference) or median");
  s->add_option("--conf", c->conf,
                "confidence array for the robust mode (default: the point map's name with pts3d... -> conf, if "
                "present, e.g. view1.conf); none: unweighted");
  s->add_option("--pp", c->pp, "principal point cx cy (default: W/2 H/2)")->expected(2);
  s->callback([c, &run] { run = [c] { return run_intrinsics(*c); }; });
}

}  // namespace skyreg::app
