#include "skyreg/features/hardtfeat.hpp"

#include <vector>

#include "skyreg/core/error.hpp"
#include "skyreg/io/checkpoint.hpp"
#include "skyreg/io/ndarray.hpp"
#include "skyreg/model/tensor_io.hpp"

namespace skyreg::features {

HardTFeat::HardTFeat(const std::string& path) {
  const io::CheckpointReader r(path);
  const std::map<std::string, std::vector<int64_t>> expected = {
      {"features.0.weight", {32, 1, 7, 7}},    {"features.0.bias", {32}},
      {"features.3.weight", {64, 32, 6, 6}},   {"features.3.bias", {64}},
      {"classifier.1.weight", {128, 64, 8, 8}}, {"classifier.1.bias", {128}},
  };
  for (const auto& [key, shape] : expected) {
    if (!r.has(key)) fail(path + ": not HardTFeat weights (no tensor '" + key + "')");
    if (r.info(key).shape != shape)
      fail(path + ": '" + key + "' has shape " + io::shape_string(r.info(key).shape) + ", expected " + io::shape_string(shape));
    w_[key] = model::to_tensor(r.read(key)).to(torch::kFloat32).contiguous();
  }
}

torch::Tensor HardTFeat::describe(const torch::Tensor& patches) const {
  if (patches.dim() != 4 || patches.size(1) != 1 || patches.size(2) != kPatchSize || patches.size(3) != kPatchSize)
    fail("HardTFeat takes patches of shape [N, 1, 32, 32]");
  const int64_t n = patches.size(0);
  if (n == 0) return torch::zeros({0, kDimension});
  const torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> out;
  // Chunks bound the activations (32 x 26 x 26 floats a patch) on a large reference.
  for (int64_t begin = 0; begin < n; begin += 4096) {
    torch::Tensor x = patches.narrow(0, begin, std::min<int64_t>(4096, n - begin)).to(torch::kFloat32);
    const torch::Tensor flat = x.reshape({x.size(0), -1});
    // The authors' input_norm: the unbiased standard deviation, plus 1e-7 (a flat patch gives zeros).
    const torch::Tensor mean = flat.mean(1).view({-1, 1, 1, 1}), sd = flat.std(1, true).view({-1, 1, 1, 1}) + 1e-7;
    x = (x - mean) / sd;
    // tanh then a 2x2 max-pool, as max then tanh (tanh rises: the same values) on a quarter of the
    // elements, the max of four strided views (Debian's libtorch 1.13 on 2 cores, 4096 patches:
    // 0.79 s against 1.6 s for tanh and max_pool2d).
    x = torch::conv2d(x, w_.at("features.0.weight"), w_.at("features.0.bias"));
    using torch::indexing::None;
    using torch::indexing::Slice;
    const auto at = [&](int r, int c) { return x.index({Slice(), Slice(), Slice(r, None, 2), Slice(c, None, 2)}); };
    x = torch::tanh(torch::maximum(torch::maximum(at(0, 0), at(0, 1)), torch::maximum(at(1, 0), at(1, 1))));
    x = torch::tanh(torch::conv2d(x, w_.at("features.3.weight"), w_.at("features.3.bias")));
    // The last 8x8 convolution covers its whole 8x8 input: a matrix product (0.09 s against 0.33).
    const torch::Tensor& w3 = w_.at("classifier.1.weight");
    x = torch::tanh(torch::addmm(w_.at("classifier.1.bias"), x.reshape({x.size(0), -1}), w3.reshape({w3.size(0), -1}).t()));
    out.push_back(x / torch::sqrt((x * x).sum(1, true) + 1e-8));  // the authors' L2Norm
  }
  return torch::cat(out, 0);
}

}  // namespace skyreg::features
