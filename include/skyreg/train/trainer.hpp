#pragma once
// Training the MASt3R network (libtorch): the confidence-weighted regression loss, the learning-rate
// schedule, and the training loop (AdamW, accumulation, clipping, checkpoints with exact resume,
// logs, per-epoch validation with the benchmark protocol, c10d data parallelism).
#include <torch/torch.h>

#include <functional>
#include <string>

#include "skyreg/train/options.hpp"

namespace skyreg::train {

struct LossParts {
  torch::Tensor loss;       // scalar, differentiable: mean over the batch of the two views' terms
  double regression = 0;    // mean per-pixel distance (normalised units), both views
};
// DUSt3R's ConfLoss(Regr3D(L21)): points of both views (B,H,W,3) in the reference frame, with
// confidences C (B,H,W) and validity (B,H,W) bool. With norm "avg_dis" the prediction and the ground
// truth are each divided by their mean distance to the reference camera over the valid pixels of
// both views (DUSt3R's scale normalisation); "none" keeps metres (MASt3R's metric variant). Per
// view and sample: mean over valid pixels of C * ||X - X_gt|| - alpha * log C; views summed, samples
// averaged (so the mean over processes of equal shares is the mean over the whole batch).
LossParts confidence_loss(const torch::Tensor& pred1, const torch::Tensor& conf1, const torch::Tensor& gt1,
                          const torch::Tensor& valid1, const torch::Tensor& pred2, const torch::Tensor& conf2,
                          const torch::Tensor& gt2, const torch::Tensor& valid2, double alpha,
                          const std::string& norm = "avg_dis");

// Linear warm-up to lr over `warmup` steps, then cosine decay to lr * min_lr_ratio at `steps`.
double learning_rate(const TrainOptions& o, int64_t step);

struct TrainHooks {  // for tests: change a step's inputs (e.g. poison one with NaN)
  std::function<void(int64_t step, torch::Tensor& query, torch::Tensor& ref)> before_forward;
};

// Runs (or resumes) a training job; rank, world size and the rendezvous come from RANK, WORLD_SIZE,
// MASTER_ADDR, MASTER_PORT (one process when WORLD_SIZE is unset). Throws skyreg::Error on bad input.
TrainReport run_training(const TrainOptions& o, const TrainHooks& hooks = {});

}  // namespace skyreg::train
