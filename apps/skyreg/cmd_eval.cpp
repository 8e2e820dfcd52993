// skyreg eval / eval-merge: the SkyReg benchmark protocol (dense and median-GPS), sharding and merging.
#include <cmath>
#include <cstdio>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/eval/dataset_eval.hpp"
#include "skyreg/io/json.hpp"

namespace skyreg::app {

namespace {
struct EvalCli {
  std::string gt, pred, json, csv, shard = "0/1", earth;  // earth empty: the sphere, not given
  double radius_m = geo::kSkyRegEarthRadiusM;
  long limit = -1;
  int threads = 0;
  bool quiet = false;
};

void write_outputs(const eval::EvalReport& r, const std::string& json, const std::string& csv) {
  if (!json.empty()) io::write_json(json, eval::to_json(r));
  if (!csv.empty()) write_text_atomically(csv, eval::to_csv(r));
}

// A map over 1000 km from its ground truth is scored as it is, but is more likely a file in other
// units (radians) or of another place than a registration: said, once per image.
void note_far(const eval::ImageRow& row) {
  if (row.dense && row.dense->median_m > 1e6)
    std::fprintf(stderr, "note: %s is %.0f km from its ground truth (degrees expected: radians? another place?)\n",
                 row.name.c_str(), row.dense->median_m / 1000);
}

int run_eval_cli(const EvalCli& c) {
  eval::EvalOptions o;
  o.gt = c.gt;
  o.pred = c.pred;
  o.radius_m = c.radius_m;
  if (!(o.radius_m > 0 && std::isfinite(o.radius_m))) fail("--radius-m must be a positive number of metres");
  o.earth = geo::EarthModel::parse(c.earth.empty() ? "sphere" : c.earth);
  o.earth_given = !c.earth.empty();
  o.limit = c.limit;
  if (c.limit != -1 && c.limit < 1) fail("--limit must be at least 1, got " + std::to_string(c.limit));
  o.threads = c.threads;
  o.progress = !c.quiet;
  eval::parse_shard(c.shard, o.shard_index, o.shard_count);
  const bool folder = path_is_directory(c.gt);
  o.on_row = [&](const eval::ImageRow& row) {
    if (row.missing) std::fprintf(stderr, "missing prediction: %s\n", row.name.c_str());
    else if (!row.dense_error.empty()) std::fprintf(stderr, "failed: %s: %s\n", row.name.c_str(), row.dense_error.c_str());
    else if (!row.median_gps_error.empty())
      std::fprintf(stderr, "failed (median-GPS): %s: %s\n", row.name.c_str(), row.median_gps_error.c_str());
    note_far(row);
  };
  if (!folder) o.on_row = nullptr;
  const eval::EvalReport r = eval::run_eval(o);
  if (!folder) {  // single image: a failure is the answer, as one error line
    const auto& row = r.rows.at(0);
    if (row.missing) fail(c.pred, "no prediction found for " + row.name);
    if (!row.dense_error.empty()) throw Error(row.dense_error);
    if (!row.median_gps_error.empty()) throw Error(row.median_gps_error);
  }
  write_outputs(r, c.json, c.csv);
  std::printf("%s", eval::format_table(r).c_str());
  if (!folder) {
    note_far(r.rows[0]);
    const auto& d = *r.rows[0].dense;
    std::printf("%s: %lld valid pixels, median %.3f m, mean %.3f m, p95 %.3f m, median-GPS %.3f m\n",
                r.rows[0].name.c_str(), (long long)d.num_valid, d.median_m, d.mean_m, d.p95_m,
                r.rows[0].median_gps->dist_m);
  }
  // A shard's part may hold no prediction while the others do (its JSON is written for the merge).
  if (folder && o.shard_count == 1 && r.dense.evaluated == 0 && r.median_gps.evaluated == 0)
    fail(c.gt, "no image could be evaluated (" + std::to_string(r.dense.missing) + " missing, " +
                   std::to_string(r.dense.failed) + " failed)");
  return 0;
}

struct MergeCli {
  std::vector<std::string> inputs;
  std::string json, csv;
};

int run_merge(const MergeCli& c) {
  std::vector<eval::EvalReport> parts;
  for (const auto& p : c.inputs) parts.push_back(eval::report_from_json(io::read_json(p), p));
  const eval::EvalReport r = eval::merge_reports(parts, c.inputs);
  write_outputs(r, c.json, c.csv);
  std::printf("%s", eval::format_table(r).c_str());
  return 0;
}
}  // namespace

void add_eval_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<EvalCli>();
  CLI::App* s = app.add_subcommand("eval", "Benchmark protocol: dense and median-GPS geodetic error, Recall@20/30/40/50");
  s->add_option("--gt", c->gt, "ground truth: frame/eval NPZ file or folder (searched recursively)")->required();
  s->add_option("--pred", c->pred, "predictions: NPZ file or folder (matched by relative path, then file name)")
      ->required();
  s->add_option("--json", c->json, "write totals and per-image results as JSON");
  s->add_option("--csv", c->csv, "write one CSV line per image");
  s->add_option("--radius-m", c->radius_m, "Earth radius for the Haversine distance (default 6371008.8)");
  s->add_option("--earth", c->earth, "earth model for frame-NPZ ground truth: sphere (default), sphere:<R>, wgs84");
  s->add_option("--limit", c->limit, "evaluate only the first N ground-truth files (sorted)");
  s->add_option("--shard", c->shard, "evaluate shard i of n (0-based, i/n), files i, i+n, i+2n, ...");
  s->add_option("--threads", c->threads, "worker threads (default: all cores)");
  s->add_flag("-q,--quiet", c->quiet, "no progress bar");
  s->callback([c, &run] { run = [c] { return run_eval_cli(*c); }; });
}

void add_eval_merge_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<MergeCli>();
  CLI::App* s = app.add_subcommand("eval-merge", "Merge the JSON results of eval shards exactly");
  s->add_option("inputs", c->inputs, "JSON files written by skyreg eval --json")->required();
  s->add_option("--json", c->json, "merged JSON output");
  s->add_option("--csv", c->csv, "merged per-image CSV");
  s->callback([c, &run] { run = [c] { return run_merge(*c); }; });
}

}  // namespace skyreg::app
