// `skyreg train` as users run it: two data-parallel processes (c10d Gloo) against one, SIGKILL and
// resume, and bad input.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "train/train_fixture.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {

const std::string& data_folder() { return test::small_synth("cli_train", "data", "urban", 2, 4, 21); }

std::string train_cmd(const std::string& out, const std::string& extra) {
  return std::string(SKYREG_BINARY) + " train --data " + data_folder() + " --split all --val-split none --size 64 " +
         "--threads 1 --seed 4 --quiet --out " + out + " " + extra;
}

int run(const std::string& cmd) { return std::system((cmd + " >/dev/null 2>&1").c_str()); }

std::map<std::string, std::vector<double>> weights(const std::string& path) { return test::checkpoint_weights(path); }

std::vector<std::string> log_column(const std::string& path, size_t col) {
  std::ifstream in(path);
  std::vector<std::string> v;
  std::string line;
  std::getline(in, line);
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string c;
    for (size_t i = 0; i <= col; ++i) std::getline(ss, c, ',');
    v.push_back(c);
  }
  return v;
}

}  // namespace

// One optimiser step on a batch of four, by one process and by two processes with two pairs each:
// with the gradients averaged through Gloo the updates agree.
TEST(TrainCli, TwoGlooProcessesMatchOneProcess) {
  const std::string single = test::temp_path("cli_train", "single"), dp = test::temp_path("cli_train", "dp"),
                    init = test::temp_path("cli_train", "init");
  // Start both from saved weights, so the comparison sees only the update.
  ASSERT_EQ(run(train_cmd(init, "--steps 1 --batch 1 --lr 1e-12 --warmup 0")), 0);
  const std::string common = "--init " + init + "/model.safetensors --steps 1 --warmup 0 --lr 1e-3 --crop-min 1";
  ASSERT_EQ(run(train_cmd(single, common + " --batch 4")), 0);
  const int port = 20000 + int(::getpid() % 20000);
  const std::string env = "WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=" + std::to_string(port);
  const std::string both = "(RANK=1 " + env + " " + train_cmd(dp, common + " --batch 2") + " >/dev/null 2>&1 & " +
                           "RANK=0 " + env + " " + train_cmd(dp, common + " --batch 2") + "; r=$?; wait $! && exit $r)";
  ASSERT_EQ(std::system(both.c_str()), 0);
  const auto w0 = weights(init + "/model.safetensors"), w1 = weights(single + "/model.safetensors"),
             w2 = weights(dp + "/model.safetensors");
  ASSERT_EQ(w1.size(), w2.size());
  double moved = 0, worst = 0;
  for (const auto& [k, v] : w1) {
    const auto& u = w2.at(k);
    const auto& o = w0.at(k);
    for (size_t i = 0; i < v.size(); ++i) {
      moved = std::max(moved, std::abs(v[i] - o[i]));
      worst = std::max(worst, std::abs(v[i] - u[i]));
    }
  }
  EXPECT_GT(moved, 5e-4);   // the step did move the weights (lr 1e-3)
  EXPECT_LT(worst, 2e-5);   // and both runs moved them the same way (float summation order aside)
  const double l1 = std::stod(log_column(single + "/train_log.csv", 3).at(0)),
               l2 = std::stod(log_column(dp + "/train_log.csv", 3).at(0));
  EXPECT_NEAR(l1, l2, 1e-5 * std::abs(l1));  // the logged loss is the mean over both processes
}

TEST(TrainCli, SigkillThenResumeEqualsAnUninterruptedRun) {
  const std::string straight = test::temp_path("cli_train", "straight"), killed = test::temp_path("cli_train", "killed");
  const std::string args = "--steps 12 --batch 2 --checkpoint-every 3 --lr 1e-3 --warmup 2";
  ASSERT_EQ(run(train_cmd(straight, args)), 0);
  ASSERT_TRUE(test::kill_when(train_cmd(killed, args),
                              [&] { return fs::exists(killed + "/checkpoints/step_00000006/state.json"); }))
      << "training finished before it could be killed";
  EXPECT_FALSE(fs::exists(killed + "/model.safetensors"));
  ASSERT_EQ(run(train_cmd(killed, args + " --resume")), 0);
  const auto a = weights(straight + "/model.safetensors"), b = weights(killed + "/model.safetensors");
  for (const auto& [k, v] : a) EXPECT_EQ(v, b.at(k)) << k;
  const auto steps = log_column(killed + "/train_log.csv", 0);
  ASSERT_EQ(steps.size(), 12u);  // every step logged once, none repeated after the restart
  for (size_t i = 0; i < steps.size(); ++i) EXPECT_EQ(steps[i], std::to_string(i));
  for (const auto& e : fs::directory_iterator(killed + "/checkpoints"))  // only complete checkpoints remain trusted
    if (e.path().filename().string().rfind("step_", 0) == 0) {
      EXPECT_TRUE(fs::exists(e.path() / "state.json"));
    }
  // model info says what training recorded; a resume at --steps trains nothing and says so.
  const std::string info = test::temp_path("cli_train", "info.txt");
  ASSERT_EQ(std::system((std::string(SKYREG_BINARY) + " model info " + killed + "/model.safetensors >" + info).c_str()), 0);
  std::ifstream in(info);
  const std::string text((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(text.find("trained        12 steps, at 64 px"), std::string::npos) << text;
  const std::string again = test::temp_path("cli_train", "again.txt");
  ASSERT_EQ(std::system((train_cmd(killed, args + " --resume") + " >" + again + " 2>&1").c_str()), 0);
  std::ifstream in2(again);
  const std::string said((std::istreambuf_iterator<char>(in2)), {});
  EXPECT_NE(said.find("nothing trained: the run is at step 12 already"), std::string::npos) << said;
}

TEST(TrainCli, BadInputGivesOneErrorLine) {
  const std::string out = test::temp_path("cli_train", "bad"), err = test::temp_path("cli_train", "err.txt");
  const std::string empty = test::temp_path("cli_train", "empty");
  fs::create_directories(empty);
  std::ofstream(empty + "/manifest.json") << R"({"pairs": [], "preset": "urban"})";
  const std::string cmd = std::string(SKYREG_BINARY) + " train --data " + empty + " --out " + out + " 2>" + err;
  EXPECT_NE(std::system(cmd.c_str()), 0);
  std::ifstream in(err);
  std::string all((std::istreambuf_iterator<char>(in)), {});
  EXPECT_NE(all.find("skyreg: error: "), std::string::npos) << all;
  EXPECT_NE(all.find("no training pairs"), std::string::npos) << all;
  const std::string bad_env = "WORLD_SIZE=2 RANK=5 " + std::string(SKYREG_BINARY) + " train --data " + data_folder() +
                              " --split all --out " + out + " 2>" + err;
  EXPECT_NE(std::system(bad_env.c_str()), 0);
  std::ifstream in2(err);
  std::string all2((std::istreambuf_iterator<char>(in2)), {});
  EXPECT_NE(all2.find("RANK must be set to 0..1"), std::string::npos) << all2;
}
