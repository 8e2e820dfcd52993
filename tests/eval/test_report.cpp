// Dataset-level results: recall conventions, JSON round trip, and exact shard merging.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "skyreg/core/error.hpp"
#include "skyreg/eval/dataset_eval.hpp"
#include "skyreg/eval/report.hpp"

using namespace skyreg;
using namespace skyreg::eval;

namespace {
const std::string kCases = std::string(SKYREG_TEST_DATA) + "/eval_cases";
EvalReport run(int shard, int count, int limit = -1) {
  EvalOptions o;
  o.gt = kCases + "/gt";
  o.pred = kCases + "/pred";
  o.progress = false;
  o.shard_index = shard;
  o.shard_count = count;
  o.limit = limit;
  return run_eval(o);
}
}  // namespace

TEST(Report, RecallOverAllImagesAndOverEvaluated) {
  EvalReport r;
  r.total = 4;
  for (size_t i = 0; i < 4; ++i) {
    ImageRow row;
    row.index = i;
    row.name = "img" + std::to_string(i);
    if (i == 3) row.missing = true;
    else {
      DenseResult d;
      d.median_m = 10.0 * double(i + 1) + (i == 1 ? 0.0 : 0.5);  // 10.5, 20 (boundary, counts), 30.5
      row.dense = d;
      MedianGpsResult m;
      m.dist_m = 5;
      row.median_gps = m;
    }
    r.rows.push_back(row);
  }
  r.summarise();
  EXPECT_EQ(r.dense.evaluated, 3u);
  EXPECT_EQ(r.dense.missing, 1u);
  EXPECT_DOUBLE_EQ(r.dense.mean_ge_m, (10.5 + 20 + 30.5) / 3);
  EXPECT_DOUBLE_EQ(r.dense.recall[0], 2.0 / 4);            // <= 20 m, over all GT images
  EXPECT_DOUBLE_EQ(r.dense.recall_evaluated[0], 2.0 / 3);  // the reference tool's convention
  EXPECT_DOUBLE_EQ(r.dense.recall[1], 2.0 / 4);
  EXPECT_DOUBLE_EQ(r.dense.recall[2], 3.0 / 4);
  EXPECT_DOUBLE_EQ(r.median_gps.recall[0], 3.0 / 4);
}

TEST(Report, ShardsMergeExactlyIntoTheFullRun) {
  const EvalReport full = run(0, 1);
  const EvalReport merged = merge_reports({run(2, 3), run(0, 3), run(1, 3)});
  auto a = to_json(full), b = to_json(merged);
  a.erase("shard");
  b.erase("shard");
  EXPECT_EQ(a.dump(), b.dump());
  // Via JSON too, as eval-merge does it.
  const EvalReport via_json = merge_reports({report_from_json(to_json(run(0, 2)), "a"),
                                             report_from_json(to_json(run(1, 2)), "b")});
  auto c = to_json(via_json);
  c.erase("shard");
  EXPECT_EQ(a.dump(), c.dump());
  EXPECT_THROW(merge_reports({run(0, 2), run(0, 2)}), Error);  // the same shard twice
}

// Parts that are not one run's shards: merged, they would describe part of a benchmark, or two
// runs, as one.
TEST(Report, MergeRefusesPartsThatAreNotOneRunsShards) {
  const auto error = [](const std::vector<EvalReport>& parts) {
    try {
      merge_reports(parts);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string();
  };
  EXPECT_NE(error({run(0, 2)}).find("shard(s) 1/2 not given"), std::string::npos) << error({run(0, 2)});
  EXPECT_NE(error({run(0, 2), run(1, 4)}).find("is one of 4"), std::string::npos);
  EvalReport other = run(1, 2);
  other.pred = "elsewhere";
  EXPECT_NE(error({run(0, 2), other}).find("another --pred"), std::string::npos);
  other = run(1, 2);
  other.earth = "wgs84";
  EXPECT_NE(error({run(0, 2), other}).find("another --earth"), std::string::npos);
  EXPECT_NE(error({run(0, 2, 5), run(1, 2)}).find("another --limit"), std::string::npos);
  EXPECT_EQ(error({run(0, 2), run(1, 2)}), "");
}

TEST(Report, LimitTakesTheFirstSortedFiles) {
  const EvalReport r = run(0, 1, 3);
  ASSERT_EQ(r.total, 3u);
  EXPECT_EQ(r.rows[0].name, "chicago/a_noise.npz");
  EXPECT_EQ(r.rows[2].name, "chicago/j_missing.npz");
}

TEST(Report, ShardParsing) {
  int i = 0, n = 0;
  parse_shard("2/5", i, n);
  EXPECT_EQ(i, 2);
  EXPECT_EQ(n, 5);
  for (const char* bad : {"5/5", "-1/3", "1", "a/b", "1/0", "1/2x"}) EXPECT_THROW(parse_shard(bad, i, n), Error) << bad;
}

TEST(Report, CsvAndTable) {
  const EvalReport r = run(0, 1);
  const std::string csv = to_csv(r);
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 12);
  EXPECT_NE(csv.find("\"chicago/j_missing.npz\",missing"), std::string::npos);
  const std::string table = format_table(r);
  EXPECT_NE(table.find("pixel-wise"), std::string::npos);
  EXPECT_NE(table.find("median-GPS"), std::string::npos);
}

// Table cells: two decimals right-aligned, and "-" for a mean or recall over no image (NaN), never
// "nan", so that a column stays readable and aligned.
TEST(Report, TableCellsShowADashWhereAValueIsUndefined) {
  EXPECT_EQ(fixed_or_dash(1.234, 9), "     1.23");
  EXPECT_EQ(fixed_or_dash(-0.5, 6), " -0.50");
  EXPECT_EQ(fixed_or_dash(std::nan(""), 9), "        -");
  EXPECT_EQ(fixed_or_dash(std::numeric_limits<double>::infinity(), 6), "     -");
  EXPECT_EQ(fixed_or_dash(123456.789, 6), "123456.79");  // wider than the column: all digits kept
}
