// The training loop on a tiny synthetic benchmark: loss falls, exact resume, NaN steps, freezing,
// bad input.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "skyreg/io/checkpoint.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/train/trainer.hpp"
#include "train/train_fixture.hpp"

namespace fs = std::filesystem;
using namespace skyreg;

namespace {

const std::string& data_folder() { return test::small_synth("trainer", "data", "urban", 2, 3, 11); }

train::TrainOptions small_run(const std::string& out) {
  train::TrainOptions o;
  o.data = {{data_folder(), 1.0}};
  o.split = "all";
  o.val_split = "test";
  o.val_max = 1;
  o.out = test::temp_path("trainer", out);
  fs::remove_all(o.out);
  o.steps = 6;
  o.batch = 2;
  o.long_side = 64;
  o.lr = 1e-3;
  o.warmup = 2;
  o.checkpoint_every = 3;
  o.threads = 1;
  o.seed = 3;
  o.progress = false;
  return o;
}

std::map<std::string, std::vector<double>> weights(const std::string& path) { return test::checkpoint_weights(path); }

std::vector<std::vector<std::string>> csv(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::vector<std::string>> rows;
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> r;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) r.push_back(c);
    rows.push_back(r);
  }
  return rows;
}

}  // namespace

TEST(Trainer, LossFallsWhenOverfittingASmallSet) {
  train::TrainOptions o = small_run("falls");
  o.steps = 40;
  o.val_split = "none";  // no validation
  o.crop_min = 1;
  o.jitter = 0;
  const train::TrainReport r = train::run_training(o);
  EXPECT_EQ(r.steps_done, 40);
  const auto rows = csv(o.out + "/train_log.csv");
  ASSERT_EQ(rows.size(), 41u);
  ASSERT_EQ(rows[0][3], "loss");
  double first = 0, last = 0;
  for (int i = 1; i <= 5; ++i) first += std::stod(rows[size_t(i)][3]), last += std::stod(rows[rows.size() - size_t(i)][3]);
  EXPECT_LT(last, 0.7 * first) << "first five " << first / 5 << ", last five " << last / 5;
  EXPECT_TRUE(fs::exists(o.out + "/model.safetensors"));
  EXPECT_EQ(io::SafetensorsReader(o.out + "/model.safetensors").metadata().at("train_long_side"), "64");
}

TEST(Trainer, ResumeAfterACrashEqualsAnUninterruptedRun) {
  train::TrainOptions a = small_run("straight");
  train::run_training(a);
  train::TrainOptions b = small_run("crashed");
  train::TrainHooks crash;
  crash.before_forward = [](int64_t step, torch::Tensor&, torch::Tensor&) {
    if (step == 4) throw skyreg::Error("simulated crash");
  };
  EXPECT_THROW(train::run_training(b, crash), skyreg::Error);
  EXPECT_TRUE(fs::exists(b.out + "/checkpoints/step_00000003/optimizer.pt"));
  EXPECT_FALSE(fs::exists(b.out + "/model.safetensors"));
  b.resume = true;
  const train::TrainReport r = train::run_training(b);
  EXPECT_EQ(r.start_step, 3);
  EXPECT_EQ(r.steps_done, 3);
  const auto wa = weights(a.out + "/model.safetensors"), wb = weights(b.out + "/model.safetensors");
  ASSERT_EQ(wa.size(), wb.size());
  for (const auto& [k, v] : wa) EXPECT_EQ(v, wb.at(k)) << k;  // bit-exact: same batches, same optimiser state
  const auto la = csv(a.out + "/train_log.csv"), lb = csv(b.out + "/train_log.csv");
  ASSERT_EQ(la.size(), lb.size());  // steps 0..5 once each: the crashed run's step 3 row is not repeated
  for (size_t i = 1; i < la.size(); ++i) EXPECT_EQ(la[i][3], lb[i][3]) << "loss of step " << i - 1;
  EXPECT_EQ(csv(a.out + "/val_log.csv").size(), csv(b.out + "/val_log.csv").size());
}

TEST(Trainer, NonFiniteStepIsSkippedAndReported) {
  train::TrainOptions o = small_run("nan");
  train::TrainHooks poison;
  poison.before_forward = [](int64_t step, torch::Tensor& q, torch::Tensor&) {
    if (step == 2) q.fill_(std::nanf(""));
  };
  const train::TrainReport r = train::run_training(o, poison);
  EXPECT_EQ(r.skipped_steps, 1);
  for (const auto& [k, v] : weights(o.out + "/model.safetensors"))
    for (double x : v) ASSERT_TRUE(std::isfinite(x)) << k;
  const auto rows = csv(o.out + "/train_log.csv");
  EXPECT_EQ(rows[3][6], "1");  // step 2 marked skipped
  EXPECT_EQ(rows[4][6], "0");
}

TEST(Trainer, DivergenceStopsWithAClearError) {
  train::TrainOptions o = small_run("diverge");
  o.max_skipped = 3;
  train::TrainHooks poison;
  poison.before_forward = [](int64_t, torch::Tensor& q, torch::Tensor&) { q.fill_(std::nanf("")); };
  const std::string e = test::error_of([&] { train::run_training(o, poison); });
  EXPECT_NE(e.find("diverged: 3 consecutive steps"), std::string::npos) << e;
}

TEST(Trainer, FrozenEncoderDoesNotMove) {
  train::TrainOptions o = small_run("frozen");
  o.steps = 3;
  o.freeze = {"encoder"};
  o.val_split = "none";
  train::TrainOptions init = small_run("frozen_init");
  init.steps = 1;
  init.lr = 1e-12;  // practically the initial weights, saved
  init.val_split = "none";
  train::run_training(init);
  o.init = init.out + "/model.safetensors";
  train::run_training(o);
  const auto before = weights(o.init), after = weights(o.out + "/model.safetensors");
  size_t moved_decoder = 0;
  for (const auto& [k, v] : before) {
    if (k.rfind("enc_blocks.", 0) == 0 || k.rfind("patch_embed.", 0) == 0) {
      EXPECT_EQ(v, after.at(k)) << k;
    }
    if (k.rfind("dec_blocks.", 0) == 0 && v != after.at(k)) ++moved_decoder;
  }
  EXPECT_GT(moved_decoder, 10u);
}

// A run's folder is the run's: a new run without --resume does not overwrite it, a resume with other
// options is refused (the run would change halfway without a word in its metadata), one at its
// --steps trains nothing and changes nothing, one past them is refused, and --steps may grow.
TEST(Trainer, ARunsFolderKeepsItsRunAndItsOptions) {
  const train::TrainOptions a = small_run("owned");
  train::run_training(a);
  const std::string model = a.out + "/model.safetensors";
  const auto before = weights(model);
  const auto file_bytes = [](const std::string& f) {
    std::ifstream in(f, std::ios::binary);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  const std::string bytes = file_bytes(model);
  train::TrainOptions o = a;
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("holds a training run already (step_00000006)"),
            std::string::npos);
  o.resume = true;
  o.lr = 2e-3;
  o.batch = 1;
  const std::string e = test::error_of([&] { train::run_training(o); });
  EXPECT_NE(e.find("other options than these: batch 2 -> 1; lr 0.001 -> 0.002"), std::string::npos) << e;
  o = a;
  o.resume = true;
  EXPECT_EQ(train::run_training(o).steps_done, 0);  // at its --steps: nothing to do
  EXPECT_EQ(file_bytes(model), bytes);
  o.steps = 3;
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("is at step 6, past --steps 3"), std::string::npos);
  o.steps = 8;
  const train::TrainReport r = train::run_training(o);
  EXPECT_EQ(r.start_step, 6);
  EXPECT_EQ(r.steps_done, 2);
  EXPECT_NE(weights(model), before);
  const auto log = csv(a.out + "/train_log.csv");
  ASSERT_EQ(log.size(), 9u);  // the header and steps 0..7 once each
  EXPECT_GE(std::stod(log[7][7]), std::stod(log[6][7]));  // the seconds go on from the first run's
  // The newest two checkpoints by step are kept.
  EXPECT_FALSE(fs::exists(a.out + "/checkpoints/step_00000003"));
  EXPECT_TRUE(fs::exists(a.out + "/checkpoints/step_00000006/optimizer.pt"));
  EXPECT_TRUE(fs::exists(a.out + "/checkpoints/step_00000008/optimizer.pt"));
  EXPECT_NE(test::error_of([&] { io::CheckpointReader c(a.out + "/checkpoints/step_00000008/optimizer.pt"); })
                .find("optimiser state, not weights"),
            std::string::npos);  // as --weights or to model info: where the weights are
  // A folder spelt otherwise is the same data.
  o.steps = 9;
  o.data = {{data_folder() + "/.", 1.0}};
  EXPECT_EQ(train::run_training(o).start_step, 8);
  // Killed after its last checkpoint, before the final weights: a resume at --steps writes them.
  fs::remove(model);
  EXPECT_EQ(train::run_training(o).steps_done, 0);
  EXPECT_EQ(weights(model), weights(a.out + "/checkpoints/step_00000009/model.safetensors"));
  o.freeze = {"heads"};
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("freeze [] -> [\"heads\"]"), std::string::npos);
}

TEST(Trainer, BadInputGivesClearErrors) {
  train::TrainOptions o = small_run("bad");
  o.split = "nosuchsplit";
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("no training pairs in split 'nosuchsplit'"),
            std::string::npos);
  o = small_run("bad2");
  o.data.clear();
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("at least one --data"), std::string::npos);
  o = small_run("bad3");
  o.long_side = 70;
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("multiple of 16"), std::string::npos);
  o = small_run("bad4");
  o.config = "nosuchpreset";
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("unknown model preset"), std::string::npos);
  o = small_run("bad_amp");
  o.amp = true;
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("needs a CUDA device"), std::string::npos);
  o = small_run("bad5");
  o.freeze = {"encoder", "decoder", "heads"};
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("nothing to train"), std::string::npos);
  o = small_run("bad6");
  o.freeze = {"enocder"};
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("--freeze enocder: no parameter"), std::string::npos);
  o = small_run("bad7");
  o.checkpoint_every = 0;
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("--checkpoint-every must be at least 1"), std::string::npos);
  o = small_run("bad8");
  o.crop_min = -1;
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("--crop-min must be in (0, 1]"), std::string::npos);
  o = small_run("bad9");
  o.warmup = -5;
  EXPECT_NE(test::error_of([&] { train::run_training(o); }).find("must not be negative"), std::string::npos);
}

// End to end: a network trained on one pair registers that pair through the same path `register`
// and `bench` use (preprocessing, view order, reference frame, anchored transfer), so training and
// inference agree on every convention.
TEST(Trainer, OverfittedPairRegistersThroughTheBenchmarkPath) {
  train::TrainOptions o = small_run("overfit");
  o.data = {{test::small_synth("trainer", "one_pair", "urban", 1, 1, 77), 1.0}};
  o.val_split = "all";
  o.steps = 200;
  o.val_every = 200;
  o.warmup = 20;
  o.crop_min = 1;
  o.jitter = 0;
  o.threads = 1;
  o.checkpoint_every = 1000;
  const train::TrainReport r = train::run_training(o);
  std::printf("one pair after %lld steps: GE %.2f m\n", static_cast<long long>(r.steps_done), r.val_ge_m);
  EXPECT_LT(r.val_ge_m, 20.0);  // untrained: ~150 m (the tile centre's error)
  EXPECT_EQ(r.val_r20, 100.0);
}
