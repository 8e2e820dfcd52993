#pragma once
// Data parallelism over libtorch's c10d process groups: Gloo on CPU (NCCL would take the same
// place on GPUs), set up from the usual RANK / WORLD_SIZE / MASTER_ADDR / MASTER_PORT variables.
#include <torch/torch.h>

#include <memory>
#include <vector>

namespace skyreg::train {

// The parameters' gradients, for averaging and clipping: a parameter the loss did not reach
// (mask_token, a frozen head's input, ...) gets a zero gradient, so every process averages alike.
std::vector<torch::Tensor> gradients_of(const std::vector<torch::Tensor>& params);

class DataParallel {
 public:
  // nullptr when WORLD_SIZE is unset or 1; throws skyreg::Error on inconsistent variables or when
  // the rendezvous fails.
  static std::unique_ptr<DataParallel> from_environment();
  ~DataParallel();
  int rank() const { return rank_; }
  int world_size() const { return world_; }
  // Every tensor replaced by its mean over the processes (one flat buffer per call).
  void average(const std::vector<torch::Tensor>& tensors);
  // Every tensor replaced by rank 0's.
  void broadcast(const std::vector<torch::Tensor>& tensors);
  void barrier();

 private:
  struct Impl;
  DataParallel(int rank, int world, std::unique_ptr<Impl> impl);
  int rank_, world_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace skyreg::train
