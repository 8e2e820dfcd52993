#include "skyreg/features/aliked.hpp"

#include <algorithm>
#include <vector>

#include "skyreg/core/error.hpp"
#include "skyreg/io/checkpoint.hpp"
#include "skyreg/io/ndarray.hpp"
#include "skyreg/model/tensor_io.hpp"

namespace skyreg::features {

namespace F = torch::nn::functional;

namespace {
// Expected shape of every tensor the network uses, from the four channel widths, the descriptor
// length and the number of SDDH sample points (docs/notes/aliked_architecture.md, section 5).
std::map<std::string, std::vector<int64_t>> expected_shapes(int64_t c1, int64_t c2, int64_t c3, int64_t c4, int64_t dim,
                                                            int64_t m) {
  std::map<std::string, std::vector<int64_t>> s;
  const auto bn = [&](const std::string& n, int64_t c) {
    for (const char* p : {".weight", ".bias", ".running_mean", ".running_var"}) s[n + p] = {c};
  };
  s["block1.conv1.weight"] = {c1, 3, 3, 3};
  s["block1.conv2.weight"] = {c1, c1, 3, 3};
  bn("block1.bn1", c1);
  bn("block1.bn2", c1);
  const auto res = [&](const std::string& b, int64_t in, int64_t out, bool dcn) {
    if (dcn) {
      s[b + ".conv1.offset_conv.weight"] = {18, in, 3, 3};
      s[b + ".conv1.offset_conv.bias"] = {18};
      s[b + ".conv1.regular_conv.weight"] = {out, in, 3, 3};
      s[b + ".conv2.offset_conv.weight"] = {18, out, 3, 3};
      s[b + ".conv2.offset_conv.bias"] = {18};
      s[b + ".conv2.regular_conv.weight"] = {out, out, 3, 3};
    } else {
      s[b + ".conv1.weight"] = {out, in, 3, 3};
      s[b + ".conv2.weight"] = {out, out, 3, 3};
    }
    bn(b + ".bn1", out);
    bn(b + ".bn2", out);
    s[b + ".downsample.weight"] = {out, in, 1, 1};
    s[b + ".downsample.bias"] = {out};
  };
  res("block2", c1, c2, false);
  res("block3", c2, c3, true);
  res("block4", c3, c4, true);
  s["conv1.weight"] = {dim / 4, c1, 1, 1};
  s["conv2.weight"] = {dim / 4, c2, 1, 1};
  s["conv3.weight"] = {dim / 4, c3, 1, 1};
  s["conv4.weight"] = {dim / 4, dim, 1, 1};
  s["score_head.0.weight"] = {8, dim, 1, 1};
  s["score_head.2.weight"] = {4, 8, 3, 3};
  s["score_head.4.weight"] = {4, 4, 3, 3};
  s["score_head.6.weight"] = {1, 4, 3, 3};
  s["desc_head.agg_weights"] = {m, dim, dim};
  s["desc_head.offset_conv.0.weight"] = {2 * m, dim, 3, 3};
  s["desc_head.offset_conv.0.bias"] = {2 * m};
  s["desc_head.offset_conv.2.weight"] = {2 * m, 2 * m, 1, 1};
  s["desc_head.offset_conv.2.bias"] = {2 * m};
  s["desc_head.sf_conv.weight"] = {dim, dim, 1, 1};
  return s;
}

}  // namespace

Aliked::Aliked(const std::string& path) {
  const io::CheckpointReader r(path);
  const auto dims_of = [&](const std::string& key, size_t rank) {
    if (!r.has(key)) fail(path + ": not ALIKED weights (no tensor '" + key + "')");
    const std::vector<int64_t>& s = r.info(key).shape;
    if (s.size() != rank) fail(path + ": '" + key + "' has shape " + io::shape_string(s) + ", not of rank " + std::to_string(rank));
    return s;
  };
  const int64_t c1 = dims_of("block1.conv1.weight", 4)[0], c2 = dims_of("block2.conv1.weight", 4)[0];
  const int64_t c3 = dims_of("block3.conv1.regular_conv.weight", 4)[0];
  const int64_t c4 = dims_of("block4.conv1.regular_conv.weight", 4)[0];
  const std::vector<int64_t> agg = dims_of("desc_head.agg_weights", 3);
  const int64_t m = agg[0], dim = agg[1];
  if (dim % 4 != 0 || c4 != dim) fail(path + ": descriptor length " + std::to_string(dim) + " does not fit ALIKED");
  for (const auto& [key, shape] : expected_shapes(c1, c2, c3, c4, dim, m)) {
    if (!r.has(key)) fail(path + ": not ALIKED weights (no tensor '" + key + "')");
    if (r.info(key).shape != shape)
      fail(path + ": '" + key + "' has shape " + io::shape_string(r.info(key).shape) + ", expected " + io::shape_string(shape));
    w_[key] = model::to_tensor(r.read(key)).to(torch::kFloat32).contiguous();
  }
  dim_ = int(dim);
  m_ = int(m);
}

const torch::Tensor& Aliked::w(const std::string& name) const { return w_.at(name); }

torch::Tensor Aliked::batch_norm(const torch::Tensor& x, const std::string& bn) const {
  // Eval mode: the running statistics; eps is PyTorch's default (not stored in the file).
  return torch::batch_norm(x, w(bn + ".weight"), w(bn + ".bias"), w(bn + ".running_mean"), w(bn + ".running_var"),
                           false, 0.1, 1e-5, false);
}

torch::Tensor Aliked::conv_bn_selu(const torch::Tensor& x, const std::string& conv, const std::string& bn) const {
  return torch::selu(batch_norm(torch::conv2d(x, w(conv + ".weight"), {}, 1, 1), bn));
}

// DCNv1 (torchvision.ops.deform_conv2d, 3x3, stride 1, padding 1, one offset group, no mask), which
// libtorch lacks: each of the 9 taps samples the input bilinearly (zero outside) at its own offset,
// one grid_sample for all of them, then one matrix product with the weights. Offsets are clamped to
// a quarter of the map's larger side, as the authors do. Tap k = 3i + j reads channels 2k (dy) and
// 2k + 1 (dx) of the offsets. align_corners=false: pixel p maps to (2p + 1) / size - 1, which stays
// finite on a map one pixel wide.
torch::Tensor Aliked::deformable_conv(const torch::Tensor& x, const std::string& conv) const {
  const int64_t b = x.size(0), c = x.size(1), h = x.size(2), wd = x.size(3);
  const double max_offset = double(std::max(h, wd)) / 4.0;
  const torch::Tensor off = torch::conv2d(x, w(conv + ".offset_conv.weight"), w(conv + ".offset_conv.bias"), 1, 1)
                                .clamp(-max_offset, max_offset)
                                .view({b, 9, 2, h, wd});
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  const torch::Tensor tap_y = torch::tensor({-1.f, -1.f, -1.f, 0.f, 0.f, 0.f, 1.f, 1.f, 1.f}, f32).view({1, 9, 1, 1});
  const torch::Tensor tap_x = torch::tensor({-1.f, 0.f, 1.f, -1.f, 0.f, 1.f, -1.f, 0.f, 1.f}, f32).view({1, 9, 1, 1});
  const torch::Tensor y = torch::arange(h, f32).view({1, 1, h, 1}) + tap_y + off.select(2, 0);
  const torch::Tensor xx = torch::arange(wd, f32).view({1, 1, 1, wd}) + tap_x + off.select(2, 1);
  const torch::Tensor grid = torch::stack({(2 * xx + 1) / double(wd) - 1, (2 * y + 1) / double(h) - 1}, -1)
                                 .view({b, 9, h * wd, 2});
  const torch::Tensor taps = torch::grid_sampler(x, grid, 0, 0, false).reshape({b, c * 9, h * wd});  // bilinear, zeros
  const torch::Tensor& weight = w(conv + ".regular_conv.weight");
  return torch::matmul(weight.view({weight.size(0), c * 9}), taps).view({b, weight.size(0), h, wd});
}

torch::Tensor Aliked::res_block(const torch::Tensor& x, const std::string& blk, bool deformable) const {
  const auto conv = [&](const torch::Tensor& in, const std::string& name) {
    return deformable ? deformable_conv(in, blk + "." + name) : torch::conv2d(in, w(blk + "." + name + ".weight"), {}, 1, 1);
  };
  torch::Tensor out = torch::selu(batch_norm(conv(x, "conv1"), blk + ".bn1"));
  out = batch_norm(conv(out, "conv2"), blk + ".bn2");
  out = out + torch::conv2d(x, w(blk + ".downsample.weight"), w(blk + ".downsample.bias"));
  return torch::selu(out);
}

AlikedDense Aliked::dense(const torch::Tensor& rgb) const {
  if (rgb.dim() != 4 || rgb.size(0) != 1 || rgb.size(1) != 3 || rgb.size(2) < 1 || rgb.size(3) < 1)
    fail("ALIKED takes one RGB image [1,3,H,W]");
  torch::NoGradGuard no_grad;
  const int64_t h = rgb.size(2), wd = rgb.size(3);
  const int64_t pad_h = (32 - h % 32) % 32, pad_w = (32 - wd % 32) % 32;
  const int64_t left = pad_w / 2, top = pad_h / 2;
  const torch::Tensor img = (pad_h || pad_w) ? torch::replication_pad2d(rgb.to(torch::kFloat32),
                                                                         {left, pad_w - left, top, pad_h - top})
                                             : rgb.to(torch::kFloat32);
  const int64_t hp = img.size(2), wp = img.size(3);
  torch::Tensor x1 = conv_bn_selu(img, "block1.conv1", "block1.bn1");
  x1 = conv_bn_selu(x1, "block1.conv2", "block1.bn2");
  const torch::Tensor x2 = res_block(torch::avg_pool2d(x1, 2, 2), "block2", false);
  const torch::Tensor x3 = res_block(torch::avg_pool2d(x2, 4, 4), "block3", true);
  const torch::Tensor x4 = res_block(torch::avg_pool2d(x3, 4, 4), "block4", true);
  const auto up = [&](const torch::Tensor& t) { return torch::upsample_bilinear2d(t, {hp, wp}, true); };
  const torch::Tensor y1 = torch::selu(torch::conv2d(x1, w("conv1.weight")));
  const torch::Tensor y2 = torch::selu(torch::conv2d(x2, w("conv2.weight")));
  const torch::Tensor y3 = torch::selu(torch::conv2d(x3, w("conv3.weight")));
  const torch::Tensor y4 = torch::selu(torch::conv2d(x4, w("conv4.weight")));
  const int64_t q = dim_ / 4;
  // The score head's first layer is 1x1 on the concatenation, and upsampling is linear: apply each
  // quarter of its weights at the quarter's own resolution, then upsample 8 channels, not 3 x dim/4.
  const torch::Tensor& s0 = w("score_head.0.weight");
  torch::Tensor s = torch::conv2d(y1, s0.narrow(1, 0, q)) + up(torch::conv2d(y2, s0.narrow(1, q, q))) +
                    up(torch::conv2d(y3, s0.narrow(1, 2 * q, q))) + up(torch::conv2d(y4, s0.narrow(1, 3 * q, q)));
  s = torch::selu(s);
  s = torch::selu(torch::conv2d(s, w("score_head.2.weight"), {}, 1, 1));
  s = torch::selu(torch::conv2d(s, w("score_head.4.weight"), {}, 1, 1));
  s = torch::sigmoid(torch::conv2d(s, w("score_head.6.weight"), {}, 1, 1));
  AlikedDense d;
  d.score_map = s.narrow(2, top, h).narrow(3, left, wd).contiguous();
  d.x4 = x4;
  d.y1 = y1;
  d.y2 = y2;
  d.y3 = y3;
  d.y4 = y4;
  d.top = top;
  d.left = left;
  return d;
}

// The feature map at cropped pixels (iy, ix) [K] (long): the concatenation of y1 there and y2..y4
// upsampled there (bilinear, align_corners, as the full map's upsampling), L2-normalised -> [K, dim].
torch::Tensor Aliked::features_at(const AlikedDense& d, const torch::Tensor& iy, const torch::Tensor& ix) const {
  const int64_t hp = d.y1.size(2), wp = d.y1.size(3), q = d.y1.size(1), k = iy.size(0);
  const torch::Tensor py = iy + d.top, px = ix + d.left;
  std::vector<torch::Tensor> parts = {d.y1.view({q, hp * wp}).index_select(1, py * wp + px)};
  const torch::Tensor grid = torch::stack({px.to(torch::kFloat32) * (2.0 / double(wp - 1)) - 1,
                                           py.to(torch::kFloat32) * (2.0 / double(hp - 1)) - 1}, 1)
                                 .view({1, 1, k, 2});
  for (const torch::Tensor* y : {&d.y2, &d.y3, &d.y4}) parts.push_back(torch::grid_sampler(*y, grid, 0, 0, true).view({q, k}));
  return F::normalize(torch::cat(parts, 0).t(), F::NormalizeFuncOptions().p(2).dim(1));
}

torch::Tensor Aliked::feature_map(const AlikedDense& d) const {
  torch::NoGradGuard no_grad;
  const int64_t h = d.score_map.size(2), wd = d.score_map.size(3);
  const torch::Tensor all = torch::arange(h * wd, torch::kLong);
  return features_at(d, all.div(wd, "trunc"), all.remainder(wd)).t().reshape({1, dim_, h, wd});
}

namespace {
torch::Tensor max_pool5(const torch::Tensor& t) { return torch::max_pool2d(t, 5, 1, 2); }

// The authors' simple_nms (radius 2): local maxima over 5x5, then twice more the maxima among what
// those maxima do not suppress.
torch::Tensor simple_nms(const torch::Tensor& scores) {
  const torch::Tensor zeros = torch::zeros_like(scores);
  torch::Tensor max_mask = scores == max_pool5(scores);
  for (int i = 0; i < 2; ++i) {
    const torch::Tensor supp = max_pool5(max_mask.to(torch::kFloat32)) > 0;
    const torch::Tensor supp_scores = torch::where(supp, zeros, scores);
    const torch::Tensor new_max = supp_scores == max_pool5(supp_scores);
    max_mask = max_mask | (new_max & supp.logical_not());
  }
  return torch::where(max_mask, scores, zeros);
}
}  // namespace

AlikedKeypoints Aliked::detect(const torch::Tensor& score_map, const AlikedDetectOptions& o,
                               const torch::Tensor& allowed) const {
  torch::NoGradGuard no_grad;
  const int64_t h = score_map.size(2), wd = score_map.size(3);
  AlikedKeypoints k;
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  if (h < 5 || wd < 5) {  // the 2-pixel border leaves nothing
    k.xy = torch::zeros({0, 2}, f32);
    k.scores = k.dispersity = torch::zeros({0}, f32);
    return k;
  }
  torch::Tensor nms = simple_nms(score_map);
  nms.narrow(2, 0, 2).zero_();
  nms.narrow(2, h - 2, 2).zero_();
  nms.narrow(3, 0, 2).zero_();
  nms.narrow(3, wd - 2, 2).zero_();
  if (allowed.defined() && allowed.numel() > 0) nms = torch::where(allowed.view({1, 1, h, wd}), nms, torch::zeros_like(nms));
  const torch::Tensor flat = nms.view(-1), scores = score_map.reshape(-1);
  torch::Tensor idx;
  if (o.top_k > 0) {
    idx = std::get<1>(torch::topk(flat, std::min<int64_t>(o.top_k, flat.numel())));
  } else {
    torch::Tensor mask = flat > o.score_threshold;
    if (!(o.score_threshold > 0) || mask.sum().item<int64_t>() == 0) mask = flat > scores.mean();  // the authors' fallback
    idx = mask.nonzero().select(1, 0);
    if (o.n_limit > 0 && idx.size(0) > o.n_limit) {
      const torch::Tensor order = std::get<1>(scores.index_select(0, idx).sort(0, true));
      idx = idx.index_select(0, order.narrow(0, 0, o.n_limit));
    }
  }
  // Soft argmax over each peak's 5x5 window (temperature 0.1; the window is zero outside the map).
  const torch::Tensor ix = idx.remainder(wd), iy = idx.div(wd, "trunc");
  const torch::Tensor padded = F::pad(score_map, F::PadFuncOptions({2, 2, 2, 2})).view(-1);
  const torch::Tensor tap = torch::arange(5, torch::kLong);
  const torch::Tensor window = (iy.view({-1, 1, 1}) + tap.view({1, 5, 1})) * (wd + 4) + ix.view({-1, 1, 1}) + tap.view({1, 1, 5});
  const torch::Tensor patch = padded.index_select(0, window.reshape(-1)).view({-1, 25});
  const torch::Tensor lin = torch::linspace(-2, 2, 5, f32);
  const torch::Tensor grid = torch::stack({lin.repeat({5}), lin.repeat_interleave(5)}, 1);  // [25, 2]: (dx, dy)
  const torch::Tensor e = ((patch - std::get<0>(patch.max(1, true))) / 0.1).exp();
  const torch::Tensor e_sum = e.sum(1, true);
  const torch::Tensor residual = e.matmul(grid) / e_sum;
  const torch::Tensor dist2 = ((grid.unsqueeze(0) - residual.unsqueeze(1)) / 2.0).norm(2, -1).pow(2);
  k.dispersity = (e * dist2).sum(1) / e_sum.squeeze(1);
  k.xy = torch::stack({ix, iy}, 1).to(torch::kFloat32) + residual;
  const torch::Tensor wh = torch::tensor({float(wd - 1), float(h - 1)}, f32);
  const torch::Tensor kn = k.xy / wh * 2 - 1;
  k.scores = torch::grid_sampler(score_map, kn.view({1, 1, -1, 2}), 0, 0, true).view(-1);
  return k;
}

torch::Tensor Aliked::describe(const AlikedDense& d, const torch::Tensor& xy) const {
  torch::NoGradGuard no_grad;
  const int64_t h = d.score_map.size(2), wd = d.score_map.size(3), n = xy.size(0);
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  if (n == 0) return torch::zeros({0, dim_}, f32);
  if (h < 4 || wd < 4) fail("ALIKED describes keypoints of a map at least 4x4 pixels");
  // In chunks: each keypoint reads the feature map at 9 + 4 M pixels, [dim] each.
  constexpr int64_t kChunk = 1024;
  if (n > kChunk) {
    std::vector<torch::Tensor> parts;
    for (int64_t i = 0; i < n; i += kChunk) parts.push_back(describe(d, xy.narrow(0, i, std::min(kChunk, n - i))));
    return torch::cat(parts, 0);
  }
  const torch::Tensor wh = torch::tensor({float(wd - 1), float(h - 1)}, f32);
  // The authors' float round trip through normalised coordinates, so that truncating to the
  // patch's pixel agrees with theirs (9.9999995 and 10 truncate differently).
  const torch::Tensor pw = ((xy.to(torch::kFloat32) / wh * 2 - 1) / 2 + 0.5) * wh;
  // 3x3 patch: the corner is trunc(trunc(p) - 0.5), kept inside the map (the authors' fallback
  // patch extraction, the same as their compiled one away from the border).
  const torch::Tensor corner = (pw.to(torch::kLong).to(torch::kFloat32) - 0.5).to(torch::kLong);
  const torch::Tensor cx = corner.select(1, 0).clamp(0, wd - 4), cy = corner.select(1, 1).clamp(0, h - 4);
  const torch::Tensor tap = torch::arange(3, torch::kLong);
  const torch::Tensor py = (cy.view({-1, 1, 1}) + tap.view({1, 3, 1})).expand({n, 3, 3}).reshape(-1);
  const torch::Tensor px = (cx.view({-1, 1, 1}) + tap.view({1, 1, 3})).expand({n, 3, 3}).reshape(-1);
  const torch::Tensor patch = features_at(d, py, px).view({n, 3, 3, dim_}).permute({0, 3, 1, 2});
  const double max_offset = double(std::max(h, wd)) / 4.0;
  torch::Tensor off = torch::selu(torch::conv2d(patch, w("desc_head.offset_conv.0.weight"), w("desc_head.offset_conv.0.bias")));
  off = torch::conv2d(off, w("desc_head.offset_conv.2.weight"), w("desc_head.offset_conv.2.bias")).clamp(-max_offset, max_offset);
  off = off.view({n, 2, m_}).permute({0, 2, 1});  // [N, M, (dx, dy)]
  // Bilinear samples of the feature map at p + offset (grid_sample, align_corners, zeros outside),
  // from its values at the four surrounding pixels.
  const torch::Tensor g = (2.0 * (pw.unsqueeze(1) + off) / wh - 1).reshape({n * m_, 2});
  const torch::Tensor sx = (g.select(1, 0) + 1) / 2 * double(wd - 1), sy = (g.select(1, 1) + 1) / 2 * double(h - 1);
  const torch::Tensor x0 = sx.floor(), y0 = sy.floor();
  torch::Tensor feats = torch::zeros({n * m_, dim_}, f32);
  for (int dy = 0; dy <= 1; ++dy)
    for (int dx = 0; dx <= 1; ++dx) {
      const torch::Tensor cxf = x0 + dx, cyf = y0 + dy;
      const torch::Tensor weight = (dx ? sx - x0 : 1 - (sx - x0)) * (dy ? sy - y0 : 1 - (sy - y0)) *
                                   ((cxf >= 0) & (cxf <= wd - 1) & (cyf >= 0) & (cyf <= h - 1)).to(torch::kFloat32);
      const torch::Tensor at = features_at(d, cyf.clamp(0, h - 1).to(torch::kLong), cxf.clamp(0, wd - 1).to(torch::kLong));
      feats += at * weight.unsqueeze(1);
    }
  feats = feats.view({n, m_, dim_}).permute({0, 2, 1});  // [N, C, M]
  const torch::Tensor& sf = w("desc_head.sf_conv.weight");
  const torch::Tensor sampled = torch::selu(torch::matmul(sf.view({dim_, dim_}), feats));  // [N, C, M]
  const torch::Tensor desc =
      sampled.permute({0, 2, 1}).reshape({n, m_ * dim_}).matmul(w("desc_head.agg_weights").view({m_ * dim_, dim_}));
  return F::normalize(desc, F::NormalizeFuncOptions().p(2).dim(1));
}

}  // namespace skyreg::features
