#pragma once
// Between the project's safetensors / NdArray I/O (io module, torch-free) and torch tensors.
#include <torch/torch.h>

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "skyreg/io/ndarray.hpp"

namespace skyreg::model {

struct SafetensorsTensors {
  std::map<std::string, std::string> metadata;
  std::map<std::string, torch::Tensor> tensors;  // F16 / BF16 widened to float32, integers as int64
};
SafetensorsTensors read_safetensors_tensors(const std::string& path);
// Float tensors are written as F32 (after moving to the CPU), integer ones as I64.
void write_safetensors_tensors(const std::string& path, const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                               const std::map<std::string, std::string>& metadata = {});

torch::Tensor to_tensor(const io::NdArray& a);
io::NdArray to_ndarray(const torch::Tensor& t);

}  // namespace skyreg::model
