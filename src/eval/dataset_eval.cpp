#include "skyreg/eval/dataset_eval.hpp"

#include <exception>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <new>
#include <mutex>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/parallel.hpp"
#include "skyreg/core/progress.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/io/skyreg_formats.hpp"

namespace fs = std::filesystem;

namespace skyreg::eval {

void parse_shard(const std::string& s, int& index, int& count) {
  const auto slash = s.find('/');
  try {
    if (slash == std::string::npos) throw std::invalid_argument("");
    size_t a = 0, b = 0;
    index = std::stoi(s.substr(0, slash), &a);
    count = std::stoi(s.substr(slash + 1), &b);
    if (a != slash || b != s.size() - slash - 1) throw std::invalid_argument("");
  } catch (const std::exception&) {
    fail("--shard must look like i/n (e.g. 0/4), got '" + s + "'");
  }
  if (count < 1 || index < 0 || index >= count)
    fail("--shard i/n needs 0 <= i < n, got '" + s + "'");
}

namespace {
std::string find_prediction(const fs::path& gt_rel, const fs::path& pred_root) {
  // The ground truth's own name, then with .npz, then as a GeoTIFF (a prediction in another format).
  fs::path tif = gt_rel;
  tif.replace_extension(".tif");
  const fs::path candidates[] = {pred_root / gt_rel, pred_root / gt_rel.filename(),
                                 pred_root / fs::path(gt_rel.filename()).replace_extension(".npz"),
                                 pred_root / (gt_rel.stem().string() + ".npz"), pred_root / tif,
                                 pred_root / tif.filename()};
  for (const auto& c : candidates)
    if (fs::is_regular_file(c)) return c.string();
  return "";
}
}  // namespace

namespace {
// Runs f; any failure (ours, OpenCV's, out of memory) becomes a message that names `what`, so one
// bad file is counted as failed instead of ending the run.
template <class F>
std::string failure_of(const std::string& what, const std::vector<std::string>& paths, F&& f) {
  try {
    f();
    return "";
  } catch (const Error& e) {
    const std::string m = e.what();
    for (const auto& p : paths)
      if (m.rfind(p, 0) == 0) return m;  // readers' messages already start with their file
    return what + ": " + m;
  } catch (const std::bad_alloc&) {
    return what + ": out of memory";
  } catch (const std::exception& e) {
    return what + ": " + e.what();
  }
}
}  // namespace

namespace {
// Spherical and geodetic latitudes differ by up to 0.19 degrees (21 km): maps on a sphere and on
// WGS84 are not compared. Spheres of any radius agree (a direction has one lat/lon on all of them).
void check_same_earth(const std::string& gt_path, const std::string& pred_path, const EvalOptions& opt) {
  std::optional<geo::EarthModel> gt_earth, pred_earth;
  {
    const io::NpzReader z(gt_path);
    if (io::classify_npz(z) == io::NpzKind::Frame) {
      // Its lat/lon are computed on --earth: one its ECEF is not on (if it says) would move them.
      if (const auto on = io::declared_earth(z, gt_path); on && on->is_sphere() != opt.earth.is_sphere())
        fail(gt_path, "is a frame whose camera is in ECEF on " + on->name() + ": give --earth " + on->name());
      gt_earth = opt.earth;
    } else {
      gt_earth = io::declared_earth(z, gt_path);
      if (gt_earth && opt.earth_given && gt_earth->is_sphere() != opt.earth.is_sphere())
        fail(gt_path, "stores lat/lon on " + gt_earth->name() + "; --earth " + opt.earth.name() +
                          " is for frame NPZ ground truth (leave it out)");
    }
  }
  pred_earth = io::prediction_earth(pred_path);
  if (gt_earth && pred_earth && gt_earth->is_sphere() != pred_earth->is_sphere())
    fail(pred_path, "its lat/lon are on " + pred_earth->name() + " and the ground truth's on " + gt_earth->name() +
                        ": spherical and geodetic latitudes differ by up to 21 km, so they are not compared (make "
                        "both on one model, e.g. register or gps with --earth " + gt_earth->name() + ")");
}
}  // namespace

void evaluate_pair(const std::string& gt_path, const std::string& pred_path, const EvalOptions& opt, int threads,
                   ImageRow& row) {
  io::LatLonMap gt, pred;
  const std::vector<std::string> paths{gt_path, pred_path};
  const std::string load_error = failure_of(gt_path, paths, [&] {
    check_same_earth(gt_path, pred_path, opt);
    gt = io::read_ground_truth_npz(gt_path, opt.earth);
    pred = io::read_prediction(pred_path);
  });
  if (!load_error.empty()) {
    row.dense_error = row.median_gps_error = load_error;
    return;
  }
  const std::string pair = pred_path + " vs " + gt_path;
  PixelSelection gt_sel, pred_sel;  // made by the dense pass, reused by median-GPS
  row.dense_error = failure_of(pair, paths, [&] { row.dense = evaluate_dense(gt, pred, opt.radius_m, threads, &gt_sel, &pred_sel); });
  row.median_gps_error = failure_of(pair, paths, [&] { row.median_gps = evaluate_median_gps(gt, pred, opt.radius_m, &gt_sel, &pred_sel); });
}

EvalReport run_eval(const EvalOptions& opt) {
  if (!path_exists(opt.gt)) fail(opt.gt, "no such file or folder (--gt)");
  if (!path_exists(opt.pred)) fail(opt.pred, "no such file or folder (--pred)");
  const bool gt_dir = path_is_directory(opt.gt), pred_dir = path_is_directory(opt.pred);
  if (gt_dir && !pred_dir) fail(opt.pred, "--gt is a folder, so --pred must be a folder too");

  struct Job { size_t index; std::string name, gt, pred, error; };
  std::vector<Job> jobs;
  size_t all = 0;
  if (gt_dir) {
    std::vector<std::string> rel = opt.gt_files.empty() ? list_files_recursive(opt.gt, ".npz") : opt.gt_files;
    // A benchmark folder (synth, build) holds its references' NPZ files beside the queries: those its
    // manifest names as references are not queries. (Only those: a manifest that shards left
    // incomplete must not drop queries.) The listing's order is kept.
    const fs::path manifest = fs::path(opt.gt) / "manifest.json";
    size_t references = 0;
    if (opt.gt_files.empty() && fs::is_regular_file(manifest)) {
      const nlohmann::json m = io::read_json(manifest.string());
      std::set<std::string> refs;
      if (m.contains("pairs") && m["pairs"].is_array())
        for (const auto& p : m["pairs"]) {
          if (p.contains("reference") && p["reference"].is_string()) {
            fs::path r = fs::path(p["reference"].get<std::string>()).lexically_normal();
            refs.insert(r.string());
            refs.insert(r.replace_filename("tile_gps.npz").string());  // a tile's lat/lon map beside it
          }
        }
      std::vector<std::string> kept;
      for (auto& r : rel)
        if (!refs.count(fs::path(r).lexically_normal().string())) kept.push_back(std::move(r));
      references = rel.size() - kept.size();
      rel = std::move(kept);
    }
    if (opt.limit >= 0 && size_t(opt.limit) < rel.size()) rel.resize(size_t(opt.limit));
    all = rel.size();
    // A prediction found by file name alone (at the prediction root) for two ground-truth files of
    // one name in different folders would be scored against both: those are not paired. Counted over
    // every file, so that each shard decides alike.
    std::vector<std::string> found(rel.size());
    std::vector<uint8_t> by_name(rel.size(), 0);  // found by name alone, not at the same relative path
    std::map<std::string, size_t> uses;  // of predictions found by name alone
    for (size_t i = 0; i < rel.size(); ++i) {
      found[i] = find_prediction(rel[i], opt.pred);
      by_name[i] = !found[i].empty() && found[i] != (fs::path(opt.pred) / rel[i]).string();
      if (by_name[i]) ++uses[found[i]];
    }
    for (size_t i = 0; i < rel.size(); ++i) {
      if (int(i % size_t(opt.shard_count)) != opt.shard_index) continue;
      Job j{i, rel[i], (fs::path(opt.gt) / rel[i]).string(), found[i], ""};
      if (by_name[i] && uses[found[i]] > 1)
        j.error = found[i] + ": matched by file name alone to " + std::to_string(uses[found[i]]) +
                  " ground-truth files; lay the predictions out like the ground truth's folders";
      jobs.push_back(std::move(j));
    }
    if (all == 0)
      fail(opt.gt, references ? "no query .npz files in the ground-truth folder (" + std::to_string(references) +
                                    " are references its manifest.json names)"
                              : std::string("no .npz files in the ground-truth folder"));
  } else {
    const fs::path g(opt.gt);
    all = 1;
    jobs.push_back({0, g.filename().string(), opt.gt,
                    pred_dir ? find_prediction(g.filename(), opt.pred) : opt.pred, ""});
  }

  EvalReport report;
  report.radius_m = opt.radius_m;
  report.earth = opt.earth.name();
  report.limit = opt.limit;
  report.all = long(all);
  report.gt = opt.gt;
  report.pred = opt.pred;
  report.shard = std::to_string(opt.shard_index) + "/" + std::to_string(opt.shard_count);
  report.total = jobs.size();
  report.rows.resize(jobs.size());

  const int T = opt.threads > 0 ? opt.threads : default_thread_count();
  const int workers = std::max(1, std::min<int>(T, int(jobs.size())));
  const int inner = std::max(1, T / workers);  // a single big image still uses every core
  Progress progress("eval", jobs.size(), opt.progress && jobs.size() > 1);
  std::mutex cb_mutex;
  parallel_for_each_index(jobs.size(), workers, [&](size_t k) {
    const Job& job = jobs[k];
    ImageRow& row = report.rows[k];
    row.index = job.index;
    row.name = job.name;
    row.pred = job.pred;
    if (job.pred.empty()) row.missing = true;
    else if (!job.error.empty()) row.dense_error = row.median_gps_error = job.error;
    else evaluate_pair(job.gt, job.pred, opt, inner, row);
    if (opt.on_row) {
      std::lock_guard<std::mutex> lock(cb_mutex);
      opt.on_row(row);
    }
    progress.advance(1, row.name);
  });
  progress.finish();
  report.summarise();
  return report;
}

}  // namespace skyreg::eval
