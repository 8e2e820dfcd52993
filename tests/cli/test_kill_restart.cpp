// Long jobs killed with SIGKILL mid-run and started again: no finished output is lost, nothing
// half-written is left under a real name, and a stale temporary is never read as input.
#include <gtest/gtest.h>


#include <filesystem>
#include <fstream>

#include "skyreg/core/fs.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/npz.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {
fs::path scratch() {
  return test::scratch_dir("skyreg_kill");
}

int run(const std::string& args) {
  const int rc = std::system((std::string(SKYREG_BINARY) + " " + args + " > /dev/null 2>&1").c_str());
  return WEXITSTATUS(rc);
}

bool kill_when(const std::string& args, const std::function<bool()>& ready) {
  return test::kill_when(std::string(SKYREG_BINARY) + " " + args, ready);
}

size_t count(const fs::path& dir, const std::string& ext) {
  size_t n = 0;
  if (!fs::exists(dir)) return 0;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    n += e.is_regular_file() && e.path().extension() == ext && !is_temporary_name(e.path().filename().string());
  return n;
}

// Every file under a real name opens completely: no truncated NPZ, PNG or JSON.
void expect_all_complete(const fs::path& dir) {
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file() || is_temporary_name(e.path().filename().string())) continue;
    const std::string p = e.path().string(), ext = e.path().extension().string();
    if (ext == ".npz") {
      io::NpzReader r(p);
      for (const std::string& k : r.keys()) EXPECT_NO_THROW(r.read(k)) << p;
    } else if (ext == ".png") {
      EXPECT_NO_THROW(io::read_image_bgr(p)) << p;
    } else if (ext == ".json") {
      EXPECT_NO_THROW(io::read_json(p)) << p;
    }
  }
}

std::string bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string((std::istreambuf_iterator<char>(in)), {});
}
}  // namespace

TEST(KillRestart, SynthBenchAndEvalSurviveSigkill) {
  const fs::path ref = scratch() / "ref", d = scratch() / "data";
  const std::string synth = "synth -q --preset demo --scenes 1 --views 8 --size 192x144 --tile-px 200 --seed 3 --out ";
  ASSERT_EQ(run(synth + ref.string()), 0);

  // synth: killed after its first queries, restarted: the same bytes as an uninterrupted run.
  const bool killed = kill_when(synth + d.string(), [&] { return count(d, ".npz") >= 3; });
  EXPECT_TRUE(killed) << "synth finished before it could be killed";
  if (killed) {
    expect_all_complete(d);
    // A stale temporary with the right extension must never count as data.
    std::ofstream(d / "scene_000/queries/.tmp-99999-query_007.npz") << "half";
  }
  ASSERT_EQ(run(synth + d.string()), 0);
  for (int v = 0; v < 8; ++v) {
    const std::string q = "scene_000/queries/query_00" + std::to_string(v);
    EXPECT_EQ(bytes(d / (q + ".npz")), bytes(ref / (q + ".npz"))) << q;
    EXPECT_EQ(bytes(d / (q + ".png")), bytes(ref / (q + ".png"))) << q;
  }

  // eval over the folder (the stale temporary is not an image), killed and restarted.
  const fs::path ej = scratch() / "eval.json";
  const std::string queries = "/scene_000/queries";
  ASSERT_EQ(run("eval -q --gt " + d.string() + queries + " --pred " + ref.string() + queries + " --json " + ej.string()), 0);
  EXPECT_EQ(io::read_json(ej.string())["dense"]["total"].get<int>(), 8);
  EXPECT_EQ(io::read_json(ej.string())["dense"]["mean_ge_m"].get<double>(), 0.0);

  // bench: killed once some predictions exist; what exists is complete; the restart finishes.
  const fs::path b = scratch() / "bench";
  const std::string bench = "bench -q --data " + d.string() + " --split all --methods homography,center --out " + b.string();
  if (kill_when(bench, [&] { return count(b / "homography/predictions", ".npz") >= 2; })) expect_all_complete(b);
  ASSERT_EQ(run(bench), 0);
  expect_all_complete(b);
  const auto e = io::read_json((b / "center/eval.json").string());
  EXPECT_EQ(e["dense"]["total"].get<int>(), 8);
  EXPECT_EQ(e["dense"]["evaluated"].get<int>(), 8);
  // Killed again, once it has written a new prediction: no table or evaluation of the finished run
  // is left to describe a folder whose predictions are now partly the new run's.
  const auto finished = fs::last_write_time(b / "homography/eval.json");
  const bool killed_again = kill_when(bench, [&] {
    std::error_code ec;
    for (const auto& f : fs::directory_iterator(b / "homography/predictions", ec))
      if (!is_temporary_name(f.path().filename().string()) && fs::last_write_time(f.path(), ec) > finished) return true;
    return false;
  });
  if (killed_again) {
    EXPECT_FALSE(fs::exists(b / "homography/eval.json"));
    EXPECT_FALSE(fs::exists(b / "tables.txt"));
  }
  fs::remove_all(scratch());
}
