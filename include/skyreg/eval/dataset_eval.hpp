#pragma once
// Runs the protocol over files or folders, matched like the reference evaluator: for each GT file
// (sorted like Python's sorted(rglob("*.npz"))), the prediction with the same relative path, else
// the same file name, else <stem>.npz at the prediction root.
#include <functional>
#include <string>

#include "skyreg/eval/report.hpp"

namespace skyreg::eval {

struct EvalOptions {
  std::string gt, pred;  // files or folders
  double radius_m = geo::kSkyRegEarthRadiusM;
  geo::EarthModel earth = geo::EarthModel::sphere();  // for frame-NPZ ground truth
  bool earth_given = false;  // --earth was given: an eval NPZ stored on the other model is refused
  std::vector<std::string> gt_files;                  // relative to gt (a folder): use these, not every *.npz
  long limit = -1;                                    // first N GT files, before sharding
  int shard_index = 0, shard_count = 1;
  int threads = 0;  // 0: all cores
  bool progress = true;
  // Called once per finished image (from worker threads, serialised), e.g. to log failures.
  std::function<void(const ImageRow&)> on_row;
};

// Parses "i/n" (0 <= i < n); throws a clear error otherwise.
void parse_shard(const std::string& s, int& index, int& count);

// Folder mode never throws for a bad image (it becomes a failed row); a bad --gt/--pred path does.
EvalReport run_eval(const EvalOptions& opt);

// Evaluates one (gt, pred) pair; fills the row's results or its error strings.
void evaluate_pair(const std::string& gt_path, const std::string& pred_path, const EvalOptions& opt, int threads,
                   ImageRow& row);

}  // namespace skyreg::eval
