#pragma once
// HardTFeat (Mishkin et al., "Repeatability Is Not Enough: Learning Affine Regions via
// Discriminability", 2018, ducha-aiki/affnet): TFeat's patch network (Balntas et al. 2016) trained
// with HardNet's hardest-in-batch loss. A 32x32 grey patch, normalised to zero mean and unit
// standard deviation, gives a unit-length 128-d descriptor:
//   conv 7x7 (32) -> tanh -> max-pool 2 -> conv 6x6 (64) -> tanh -> conv 8x8 (128) -> tanh -> L2.
// Weights: models/hardtfeat/ (the released ones, re-saved; its README.md says how). Parity with the
// authors' code: tests/model/test_hardtfeat.cpp.
#include <torch/torch.h>

#include <map>
#include <string>

namespace skyreg::features {

class HardTFeat {
 public:
  static constexpr int kPatchSize = 32;
  static constexpr int kDimension = 128;
  // Throws skyreg::Error naming a missing tensor or a tensor of another shape.
  explicit HardTFeat(const std::string& path);
  // patches [N, 1, 32, 32] (any scale: each is normalised) -> [N, 128], rows of unit length.
  torch::Tensor describe(const torch::Tensor& patches) const;

 private:
  std::map<std::string, torch::Tensor> w_;
};

}  // namespace skyreg::features
