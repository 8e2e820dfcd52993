#pragma once
// `skyreg train` options and report (torch-free: the CLI fills them, the torch plugin runs them).
#include <cstdint>
#include <string>
#include <vector>

namespace skyreg::train {

struct DataSource {
  std::string dir;
  double weight = 1.0;  // share of each epoch's samples (balanced mixing)
};

struct TrainOptions {
  std::vector<DataSource> data;   // --data DIR[:WEIGHT], repeatable
  std::string split = "train";
  std::string val_data;           // held-out pairs for the per-epoch benchmark; default: the first --data
  std::string val_split = "test";
  int val_max = 0;                // at most this many validation pairs (0: all)
  std::string config = "tiny";    // a preset name (tiny, official, ...) or a constructor string
  std::string init;               // start from these weights (their configuration) instead of scratch
  std::string out;
  int64_t steps = 1000;
  int batch = 4;                  // per process
  int accum = 1;                  // gradient accumulation: effective batch = batch * accum * world size
  double lr = 1e-4, min_lr_ratio = 0.01, weight_decay = 0.05, beta1 = 0.9, beta2 = 0.95;
  int64_t warmup = 100;
  double clip = 1.0;              // gradient norm clipping (0: off)
  int long_side = 128;            // network input size (paper: 512)
  double crop_min = 0.85, jitter = 0.2;
  double alpha = 0.2;             // weight of -log C in the confidence loss
  std::string norm = "avg_dis";   // avg_dis (DUSt3R's scale normalisation) or none (metric)
  int64_t epoch_pairs = 0;        // samples per epoch (0: every training pair once)
  int64_t val_every = 0;          // steps between validations (0: once per epoch)
  int64_t checkpoint_every = 100;
  bool resume = false;            // continue from the newest checkpoint in `out`
  std::vector<std::string> freeze;  // encoder, decoder, heads, or parameter-name prefixes
  uint64_t seed = 0;
  std::string device = "cpu";
  bool amp = false;               // bfloat16 autocast on CUDA
  int threads = 0, workers = 1;
  int max_skipped = 20;           // consecutive non-finite steps before giving up
  bool progress = true;
  std::string earth = "sphere";
};

struct TrainReport {
  int64_t steps_done = 0, start_step = 0, skipped_steps = 0;
  double first_loss = 0, last_loss = 0, seconds = 0, steps_per_s = 0;
  int world_size = 1, rank = 0;
  std::string model_path;
  double val_ge_m = -1, val_r20 = -1;  // the last validation (-1: none ran)
};

}  // namespace skyreg::train
