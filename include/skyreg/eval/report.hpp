#pragma once
// Dataset-level results of the benchmark protocol: per-image rows, totals, JSON/CSV/table output
// and exact merging of shard results.
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "skyreg/eval/protocol.hpp"

namespace skyreg::eval {

inline const std::vector<int>& recall_thresholds_m() {
  static const std::vector<int> t{20, 30, 40, 50};
  return t;
}

struct ImageRow {
  size_t index = 0;   // position in the sorted list of all GT files (before sharding)
  std::string name;   // GT path relative to the GT root
  std::string pred;   // prediction path used, empty when missing
  bool missing = false;
  std::optional<DenseResult> dense;
  std::optional<MedianGpsResult> median_gps;
  std::string dense_error, median_gps_error;
  std::string status() const;  // "ok", "missing", "failed" or "partial"
};

struct ProtocolSummary {
  size_t total = 0, evaluated = 0, missing = 0, failed = 0;
  double mean_ge_m = 0;  // NaN when nothing was evaluated
  std::vector<double> recall;            // over all GT images, per recall_thresholds_m()
  std::vector<double> recall_evaluated;  // over evaluated images (the reference tool's convention)
};

struct EvalReport {
  double radius_m = geo::kSkyRegEarthRadiusM;
  std::string gt, pred, shard = "0/1";
  std::string earth;    // the Earth model given for frame ground truth ("" in files from before it was kept)
  long limit = -1;      // --limit (-1: none)
  long all = -1;        // GT images before sharding (-1: not known)
  size_t total = 0;  // GT images in this run (after --limit and --shard)
  std::vector<ImageRow> rows;
  ProtocolSummary dense, median_gps;

  void summarise();  // recomputes both summaries from rows (rows sorted by index)
};

nlohmann::json to_json(const EvalReport& r);
EvalReport report_from_json(const nlohmann::json& j, const std::string& source);
// Concatenates shard reports: rows sorted by index (duplicates refused), totals recomputed. Refused
// unless the parts are one run's: the same ground truth, predictions, --radius-m, --earth and
// --limit, and shards i/n of one n, each of 0..n-1 once. `sources` (the inputs' file names) only
// label error messages.
EvalReport merge_reports(const std::vector<EvalReport>& parts, const std::vector<std::string>& sources = {});

std::string format_table(const EvalReport& r);  // paper-style table
// `v` with two decimals, right-aligned in `width` columns, or "-" where it is undefined (a mean
// or recall over no evaluated image): the tables' cell format.
std::string fixed_or_dash(double v, int width);
std::string to_csv(const EvalReport& r);         // one line per image

}  // namespace skyreg::eval
