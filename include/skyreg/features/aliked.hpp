#pragma once
// ALIKED (Zhao et al., "ALIKED: A Lighter Keypoint and Descriptor Extraction Network via Deformable
// Transformation", 2023): a small CNN with deformable convolutions gives a score map and a dense
// feature map; keypoints are the score map's local maxima refined by a soft argmax (DKD), and each
// keypoint's descriptor samples the feature map at M learned offsets around it (SDDH). Written here
// from the architecture in docs/notes/aliked_architecture.md, for the authors' released weights
// (models/aliked/); parity with their code: tests/model/test_aliked.cpp.
#include <torch/torch.h>

#include <map>
#include <string>

namespace skyreg::features {

// The network's output on one image. The feature map (dim channels at full size, hundreds of MB
// for a megapixel) is kept as its four parts, y1 at full size and y2..y4 at 1/2, 1/8 and 1/32, and
// made only where the descriptors read it (Aliked::feature_map makes all of it).
struct AlikedDense {
  torch::Tensor score_map;  // [1, 1, H, W], in (0, 1)
  torch::Tensor x4;         // [1, c4, Hp/32, Wp/32]: the deepest block's output (Hp, Wp: padded to 32)
  torch::Tensor y1, y2, y3, y4;  // [1, dim/4, Hp/s, Wp/s] for s = 1, 2, 8, 32
  int64_t top = 0, left = 0;     // the padding before the image's first row and column
};

struct AlikedKeypoints {
  torch::Tensor xy;          // [N, 2] float: (x, y) in pixels, (0, 0) the centre of the top-left pixel
  torch::Tensor scores;      // [N]: the score map at xy (bilinear)
  torch::Tensor dispersity;  // [N]: spread of the soft argmax (0: one sharp peak)
};

struct AlikedDetectOptions {
  int top_k = -1;                // > 0: the top_k non-maximum-suppressed pixels; else the threshold
  float score_threshold = 0.2f;  // the authors' default: peaks scoring above it, in raster order
  int n_limit = 5000;            // the threshold's at most (the strongest); <= 0: no limit
};

class Aliked {
 public:
  // A .pth as the authors release it (or a .safetensors of the same names). The variant (t16, n16,
  // n16rot, n32) follows from the tensors' shapes. Throws skyreg::Error naming a missing or
  // misshapen tensor.
  explicit Aliked(const std::string& weights_path);
  int dim() const { return dim_; }
  // rgb: [1, 3, H, W] float in [0, 1] (any H, W >= 1: replicate-padded to multiples of 32 inside).
  AlikedDense dense(const torch::Tensor& rgb) const;
  // On score_map [1, 1, H, W]; allowed [H, W] bool (empty: everywhere) restricts where peaks may be.
  AlikedKeypoints detect(const torch::Tensor& score_map, const AlikedDetectOptions& o,
                         const torch::Tensor& allowed = {}) const;
  // Descriptors [N, dim] (unit length) at xy [N, 2] pixels.
  torch::Tensor describe(const AlikedDense& d, const torch::Tensor& xy) const;
  // [1, dim, H, W], L2-normalised over channels: the map the authors' network returns.
  torch::Tensor feature_map(const AlikedDense& d) const;

 private:
  const torch::Tensor& w(const std::string& name) const;
  torch::Tensor conv_bn_selu(const torch::Tensor& x, const std::string& conv, const std::string& bn) const;
  torch::Tensor batch_norm(const torch::Tensor& x, const std::string& bn) const;
  torch::Tensor res_block(const torch::Tensor& x, const std::string& block, bool deformable) const;
  torch::Tensor deformable_conv(const torch::Tensor& x, const std::string& conv) const;
  torch::Tensor features_at(const AlikedDense& d, const torch::Tensor& iy, const torch::Tensor& ix) const;

  std::map<std::string, torch::Tensor> w_;
  int dim_ = 0, m_ = 0;
};

}  // namespace skyreg::features
