#include "skyreg/eval/report.hpp"

#include <filesystem>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <set>
#include <sstream>

#include "skyreg/core/error.hpp"

namespace skyreg::eval {

using nlohmann::json;

std::string ImageRow::status() const {
  if (missing) return "missing";
  if (dense && median_gps) return "ok";
  if (!dense && !median_gps) return "failed";
  return "partial";
}

namespace {
ProtocolSummary summarise_protocol(const std::vector<ImageRow>& rows, size_t total, bool dense) {
  ProtocolSummary s;
  s.total = total;
  std::vector<double> ge;
  for (const auto& r : rows) {
    if (r.missing) { ++s.missing; continue; }
    if (dense ? bool(r.dense) : bool(r.median_gps)) ge.push_back(dense ? r.dense->median_m : r.median_gps->dist_m);
    else ++s.failed;
  }
  s.evaluated = ge.size();
  double sum = 0;
  for (double g : ge) sum += g;
  s.mean_ge_m = ge.empty() ? std::nan("") : sum / double(ge.size());
  for (int tau : recall_thresholds_m()) {
    const double hits = double(std::count_if(ge.begin(), ge.end(), [&](double g) { return g <= tau; }));
    s.recall.push_back(total ? hits / double(total) : std::nan(""));
    s.recall_evaluated.push_back(ge.empty() ? std::nan("") : hits / double(ge.size()));
  }
  return s;
}

json num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

// Integers from a file that may be hostile: a float like 4e128 converted to size_t is undefined
// behaviour in C++, so only JSON integers in range are accepted.
int64_t get_int(const json& j, const char* k, int64_t fallback, int64_t lo = 0,
                int64_t hi = std::numeric_limits<int32_t>::max()) {
  if (!j.contains(k)) return fallback;
  const json& v = j.at(k);
  if (!v.is_number_integer()) throw Error(std::string("'") + k + "' must be an integer");
  const int64_t x = v.is_number_unsigned() && v.get<uint64_t>() > uint64_t(std::numeric_limits<int64_t>::max())
                        ? std::numeric_limits<int64_t>::max()
                        : v.get<int64_t>();
  if (x < lo || x > hi) throw Error(std::string("'") + k + "' is out of range");
  return x;
}
double get_num(const json& j, const char* k) {
  return j.contains(k) && j.at(k).is_number() ? j.at(k).get<double>() : std::nan("");
}

json protocol_json(const ProtocolSummary& s) {
  json rec = json::object(), rec_e = json::object();
  for (size_t i = 0; i < recall_thresholds_m().size(); ++i) {
    const std::string k = std::to_string(recall_thresholds_m()[i]);
    rec[k] = num(s.recall[i]);
    rec_e[k] = num(s.recall_evaluated[i]);
  }
  return {{"total", s.total},       {"evaluated", s.evaluated}, {"missing", s.missing}, {"failed", s.failed},
          {"mean_ge_m", num(s.mean_ge_m)}, {"recall", rec},    {"recall_evaluated", rec_e}};
}
}  // namespace

void EvalReport::summarise() {
  std::sort(rows.begin(), rows.end(), [](const ImageRow& a, const ImageRow& b) { return a.index < b.index; });
  dense = summarise_protocol(rows, total, true);
  median_gps = summarise_protocol(rows, total, false);
}

json to_json(const EvalReport& r) {
  json rows = json::array();
  for (const auto& row : r.rows) {
    json j = {{"index", row.index}, {"name", row.name}, {"status", row.status()}, {"pred", row.pred}};
    if (row.dense) {
      const auto& d = *row.dense;
      j["dense_median_m"] = num(d.median_m);
      j["dense_mean_m"] = num(d.mean_m);
      j["dense_p95_m"] = num(d.p95_m);
      j["dense_max_m"] = num(d.max_m);
      j["bias_north_m"] = num(d.bias_north_m);
      j["bias_east_m"] = num(d.bias_east_m);
      j["num_valid"] = d.num_valid;
      j["gt_shape"] = {d.gt_rows, d.gt_cols};
      j["pred_shape"] = {d.pred_rows, d.pred_cols};
    } else {
      j["dense_median_m"] = nullptr;
      j["dense_mean_m"] = nullptr;
      j["dense_p95_m"] = nullptr;
      j["num_valid"] = 0;
    }
    if (row.median_gps) {
      const auto& m = *row.median_gps;
      j["median_gps_m"] = num(m.dist_m);
      j["gt_median_lat_deg"] = m.gt_lat;
      j["gt_median_lon_deg"] = m.gt_lon;
      j["pred_median_lat_deg"] = m.pred_lat;
      j["pred_median_lon_deg"] = m.pred_lon;
      j["gt_num_valid"] = m.gt_num_valid;
      j["pred_num_valid"] = m.pred_num_valid;
    } else {
      j["median_gps_m"] = nullptr;
    }
    if (!row.dense_error.empty()) j["dense_error"] = row.dense_error;
    if (!row.median_gps_error.empty()) j["median_gps_error"] = row.median_gps_error;
    rows.push_back(std::move(j));
  }
  return {{"tool", "skyreg eval"},
          {"radius_m", r.radius_m},
          {"gt", r.gt},
          {"pred", r.pred},
          {"shard", r.shard},
          {"earth", r.earth},
          {"limit", r.limit},
          {"all", r.all},
          {"total", r.total},
          {"recall_thresholds_m", recall_thresholds_m()},
          {"dense", protocol_json(r.dense)},
          {"median_gps", protocol_json(r.median_gps)},
          {"per_image", rows}};
}

EvalReport report_from_json(const json& j, const std::string& source) {
  EvalReport r;
  try {
    if (!j.is_object() || !j.contains("per_image") || !j.contains("total"))
      fail(source, "not a skyreg eval JSON (no per_image/total)");
    if (!j.at("radius_m").is_number()) throw Error("'radius_m' must be a number");
    r.radius_m = j.at("radius_m").get<double>();
    r.gt = j.value("gt", "");
    r.pred = j.value("pred", "");
    r.shard = j.value("shard", "0/1");
    r.earth = j.value("earth", "");
    r.limit = long(get_int(j, "limit", -1, -1, int64_t(1) << 40));
    r.all = long(get_int(j, "all", -1, -1, int64_t(1) << 40));
    r.total = size_t(get_int(j, "total", 0, 0, int64_t(1) << 40));
    for (const auto& row : j.at("per_image")) {
      ImageRow x;
      if (!row.contains("index")) throw Error("a per_image row lacks 'index'");
      x.index = size_t(get_int(row, "index", 0, 0, int64_t(1) << 40));
      x.name = row.at("name").get<std::string>();
      x.pred = row.value("pred", "");
      const std::string status = row.at("status").get<std::string>();
      x.missing = status == "missing";
      x.dense_error = row.value("dense_error", "");
      x.median_gps_error = row.value("median_gps_error", "");
      if (row.contains("dense_median_m") && row.at("dense_median_m").is_number()) {
        DenseResult d;
        d.median_m = get_num(row, "dense_median_m");
        d.mean_m = get_num(row, "dense_mean_m");
        d.p95_m = get_num(row, "dense_p95_m");
        d.max_m = get_num(row, "dense_max_m");
        d.bias_north_m = get_num(row, "bias_north_m");
        d.bias_east_m = get_num(row, "bias_east_m");
        d.num_valid = get_int(row, "num_valid", 0, 0, int64_t(1) << 40);
        auto shape = [&](const char* k, int& r, int& c) {
          if (!row.contains(k)) return;
          const auto& s = row.at(k);
          if (!s.is_array() || s.size() != 2) throw Error(std::string("'") + k + "' must be [rows, cols]");
          const json pair = {{"r", s.at(0)}, {"c", s.at(1)}};
          r = int(get_int(pair, "r", 0));
          c = int(get_int(pair, "c", 0));
        };
        shape("gt_shape", d.gt_rows, d.gt_cols);
        shape("pred_shape", d.pred_rows, d.pred_cols);
        x.dense = d;
      }
      if (row.contains("median_gps_m") && row.at("median_gps_m").is_number()) {
        MedianGpsResult m;
        m.dist_m = get_num(row, "median_gps_m");
        m.gt_lat = get_num(row, "gt_median_lat_deg");
        m.gt_lon = get_num(row, "gt_median_lon_deg");
        m.pred_lat = get_num(row, "pred_median_lat_deg");
        m.pred_lon = get_num(row, "pred_median_lon_deg");
        m.gt_num_valid = get_int(row, "gt_num_valid", 0, 0, int64_t(1) << 40);
        m.pred_num_valid = get_int(row, "pred_num_valid", 0, 0, int64_t(1) << 40);
        x.median_gps = m;
      }
      r.rows.push_back(std::move(x));
    }
  } catch (const Error& e) {
    const std::string m = e.what();
    if (m.rfind(source, 0) == 0) throw;
    fail(source, "malformed skyreg eval JSON: " + m);
  } catch (const std::exception& e) {
    fail(source, std::string("malformed skyreg eval JSON: ") + e.what());
  }
  r.summarise();
  return r;
}

EvalReport merge_reports(const std::vector<EvalReport>& parts, const std::vector<std::string>& sources) {
  auto src = [&](size_t i) { return i < sources.size() ? sources[i] + ": " : std::string(); };
  if (parts.empty()) fail("nothing to merge");
  EvalReport out;
  out.radius_m = parts[0].radius_m;
  out.gt = parts[0].gt;
  out.pred = parts[0].pred;
  out.shard = "merged(" + std::to_string(parts.size()) + ")";
  out.earth = parts[0].earth;
  out.limit = parts[0].limit;
  out.all = parts[0].all;
  std::set<size_t> seen;
  std::set<int> shards;
  int shard_count = 0;
  bool all_sharded = true;
  for (size_t k = 0; k < parts.size(); ++k) {
    const EvalReport& p = parts[k];
    if (p.radius_m != out.radius_m) fail(src(k) + "computed with another --radius-m than the first input");
    const auto differs = [&](const std::string& what, const std::string& a, const std::string& b) {
      if (a != b) fail(src(k) + "another " + what + " than the first input ('" + a + "', not '" + b + "'): not one run's shards");
    };
    const auto normal = [](const std::string& s) { return std::filesystem::path(s).lexically_normal().string(); };
    differs("--gt", normal(p.gt), normal(out.gt));
    differs("--pred", normal(p.pred), normal(out.pred));
    if (!p.earth.empty() && !out.earth.empty()) differs("--earth", p.earth, out.earth);
    if (p.limit != out.limit) differs("--limit", std::to_string(p.limit), std::to_string(out.limit));
    if (p.all >= 0 && out.all >= 0 && p.all != out.all)
      fail(src(k) + "was run over " + std::to_string(p.all) + " ground-truth files, the first input over " +
           std::to_string(out.all) + ": not one run's shards");
    int i = 0, n = 0;
    char extra = 0;
    if (std::sscanf(p.shard.c_str(), "%d/%d%c", &i, &n, &extra) == 2 && n >= 1 && i >= 0 && i < n) {
      if (shard_count && n != shard_count)
        fail(src(k) + "shard " + p.shard + " is one of " + std::to_string(n) + ", the first input's one of " +
             std::to_string(shard_count));
      shard_count = n;
      if (!shards.insert(i).second) fail(src(k) + "shard " + p.shard + " is given twice");
    } else {
      all_sharded = false;
    }
    out.total += p.total;
    for (const auto& row : p.rows) {
      if (!seen.insert(row.index).second)
        fail(src(k) + "image '" + row.name + "' (index " + std::to_string(row.index) +
             ") appears in more than one input");
      out.rows.push_back(row);
    }
  }
  if (all_sharded && int(shards.size()) != shard_count) {
    std::string lack;
    for (int i = 0; i < shard_count; ++i)
      if (!shards.count(i)) lack += (lack.empty() ? "" : ", ") + std::to_string(i) + "/" + std::to_string(shard_count);
    fail("shard(s) " + lack + " not given: the merge would describe part of the benchmark as all of it");
  }
  out.summarise();
  return out;
}

std::string fixed_or_dash(double v, int width) {
  char b[64];
  if (std::isfinite(v)) std::snprintf(b, sizeof b, "%*.2f", width, v);
  else std::snprintf(b, sizeof b, "%*s", width, "-");
  return b;
}

std::string format_table(const EvalReport& r) {
  std::ostringstream s;
  char line[256];
  auto pct = [](double v) { return fixed_or_dash(100.0 * v, 6); };
  auto ge = [](double v) { return fixed_or_dash(v, 9); };
  s << "Protocol      images  eval  miss  fail     GE (m)   R@20   R@30   R@40   R@50\n";
  s << "------------  ------  ----  ----  ----  ---------  -----  -----  -----  -----\n";
  for (const auto& [label, p] : {std::pair<const char*, const ProtocolSummary*>{"pixel-wise", &r.dense},
                                 {"median-GPS", &r.median_gps}}) {
    std::snprintf(line, sizeof line, "%-12s  %6zu  %4zu  %4zu  %4zu  %s %s %s %s %s\n", label, p->total, p->evaluated,
                  p->missing, p->failed, ge(p->mean_ge_m).c_str(), pct(p->recall[0]).c_str(),
                  pct(p->recall[1]).c_str(), pct(p->recall[2]).c_str(), pct(p->recall[3]).c_str());
    s << line;
  }
  s << "GE: mean over evaluated images of the per-image error; R@tau: % of all GT images with error <= tau m";
  if (r.dense.missing + r.dense.failed + r.median_gps.failed > 0) {
    s << "\n(over evaluated images only, as the reference tool counts: pixel-wise";
    for (size_t i = 0; i < 4; ++i) s << " " << pct(r.dense.recall_evaluated[i]);
    s << "; median-GPS";
    for (size_t i = 0; i < 4; ++i) s << " " << pct(r.median_gps.recall_evaluated[i]);
    s << ")";
  }
  s << "\n";
  return s.str();
}

std::string to_csv(const EvalReport& r) {
  std::ostringstream s;
  s.precision(17);
  s << "index,name,status,num_valid,dense_median_m,dense_mean_m,dense_p95_m,median_gps_m,error\n";
  for (const auto& row : r.rows) {
    std::string name = row.name, err = row.dense_error.empty() ? row.median_gps_error : row.dense_error;
    for (auto* f : {&name, &err}) {  // RFC 4180 quoting
      std::string q = "\"";
      for (char c : *f) q += (c == '"') ? std::string("\"\"") : std::string(1, c);
      *f = q + "\"";
    }
    s << row.index << "," << name << "," << row.status() << "," << (row.dense ? row.dense->num_valid : 0) << ",";
    if (row.dense) s << row.dense->median_m << "," << row.dense->mean_m << "," << row.dense->p95_m;
    else s << ",,";
    s << ",";
    if (row.median_gps) s << row.median_gps->dist_m;
    s << "," << err << "\n";
  }
  return s.str();
}

}  // namespace skyreg::eval
