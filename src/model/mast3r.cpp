#include "skyreg/model/mast3r.hpp"

#include <sys/mman.h>

#include <chrono>
#include <cmath>
#include <functional>

#include "skyreg/core/error.hpp"
#include "skyreg/io/checkpoint.hpp"
#include "skyreg/model/tensor_io.hpp"

namespace skyreg::model {

namespace F = torch::nn::functional;
using torch::Tensor;

torch::Device parse_device(const std::string& name) {
  if (name == "cpu") return torch::kCPU;
  if (name == "cuda" || name.rfind("cuda:", 0) == 0) {
    if (!torch::cuda::is_available())
      fail("--device " + name + ": this libtorch build has no usable CUDA device (Debian's libtorch is CPU-only)");
    return torch::Device(name);
  }
  fail("unknown device '" + name + "' (cpu, cuda, cuda:N)");
}

Mast3rNet::Mast3rNet(const Mast3rConfig& c, torch::Device device, Uninitialised) : config_(c), device_(device) {
  config_.validate();
  // One allocation for every parameter, each a view into it: a 2.75 GB network is faulted in once
  // (as huge pages where the kernel offers them) instead of a thousand separate buffers.
  int64_t total = 0;
  const std::vector<ParameterSpec> specs = parameter_specs(config_);
  for (const ParameterSpec& p : specs) total += c10::multiply_integers(p.shape);
  const Tensor flat = torch::empty({total}, torch::TensorOptions().dtype(torch::kFloat32).device(device));
#ifdef MADV_HUGEPAGE
  if (device.is_cpu() && total > 0) {
    const uintptr_t a = reinterpret_cast<uintptr_t>(flat.data_ptr()), page = 1u << 21;
    const uintptr_t begin = (a + page - 1) & ~(page - 1), end = (a + uintptr_t(total) * 4) & ~(page - 1);
    if (end > begin) ::madvise(reinterpret_cast<void*>(begin), end - begin, MADV_HUGEPAGE);
  }
#endif
  int64_t at = 0;
  for (const ParameterSpec& p : specs) {
    const int64_t n = c10::multiply_integers(p.shape);
    index_[p.name] = params_.size();
    params_.emplace_back(p.name, flat.narrow(0, at, n).view(p.shape));
    at += n;
  }
}

Mast3rNet::Mast3rNet(const Mast3rConfig& c, torch::Device device) : Mast3rNet(c, device, Uninitialised{}) {
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : params_) {
    const auto& shape = t.sizes();
    const bool is_bias = name.size() > 5 && name.compare(name.size() - 5, 5, ".bias") == 0;
    if (is_bias) {
      t.zero_();
    } else if (shape.size() == 1) {
      t.fill_(1.0);  // layer norms
    } else if (name == "mask_token") {
      t.normal_(0, 0.02);
    } else if (shape.size() == 2) {
      const double a = std::sqrt(6.0 / double(shape[0] + shape[1]));  // xavier uniform
      t.uniform_(-a, a);
    } else {
      const double fan_in = double(t.numel() / shape[0]);
      t.uniform_(-1.0 / std::sqrt(fan_in), 1.0 / std::sqrt(fan_in));  // PyTorch's conv default bound
    }
  }
}

const Tensor& Mast3rNet::w(const std::string& name) const {
  const auto it = index_.find(name);
  if (it == index_.end()) fail("internal: no parameter " + name);
  return params_[it->second].second;
}

std::vector<Tensor> Mast3rNet::parameter_list() const {
  std::vector<Tensor> v;
  for (const auto& p : params_) v.push_back(p.second);
  return v;
}

int64_t Mast3rNet::parameter_count() const { return model::parameter_count(config_); }

namespace {
// The name a parameter is stored under: its own, or an alias the reference's checkpoints also use.
std::string stored_name(const std::string& name, const std::map<std::string, std::string>& aliases,
                        const std::function<bool(const std::string&)>& has) {
  if (has(name)) return name;
  for (const auto& [alias, canon] : aliases)
    if (canon == name && has(alias)) return alias;
  return name;
}
void require_finite(const Tensor& t, const std::string& source, const std::string& key) {
  if (!torch::isfinite(t).all().item<bool>()) fail(source, "tensor " + key + " holds NaN or infinite values");
}
}  // namespace

void Mast3rNet::assign(const std::map<std::string, Tensor>& values, const std::string& source) {
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto& [name, t] : values) shapes[name] = t.sizes().vec();
  check_weights_layout(config_, shapes, source);
  const auto aliases = parameter_aliases(config_);
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : params_) {
    const std::string key = stored_name(name, aliases, [&](const std::string& k) { return values.count(k) > 0; });
    const Tensor v = values.at(key).to(torch::kFloat32).to(device_);
    require_finite(v, source, key);
    t.copy_(v);
  }
}

namespace {
torch::Dtype torch_dtype(io::DType t, const std::string& path, const std::string& key) {
  switch (t) {
    case io::DType::F32: return torch::kFloat32;
    case io::DType::F16: return torch::kFloat16;
    case io::DType::BF16: return torch::kBFloat16;
    case io::DType::F64: return torch::kFloat64;
    case io::DType::I64: return torch::kInt64;
    case io::DType::I32: return torch::kInt32;
    case io::DType::I16: return torch::kInt16;
    case io::DType::I8: return torch::kInt8;
    case io::DType::U8: return torch::kUInt8;
    case io::DType::Bool: return torch::kBool;
    default: fail(path, "tensor '" + key + "' is stored as " + io::dtype_name(t) + ", which torch cannot hold");
  }
}
}  // namespace

Mast3rNet Mast3rNet::load(const std::string& path, torch::Device device) {
  const io::CheckpointReader r(path);
  const auto shapes = r.shapes();
  Mast3rNet net(config_from_checkpoint(r.metadata(), shapes, path), device, Uninitialised{});
  check_weights_layout(net.config_, shapes, path);
  const auto aliases = parameter_aliases(net.config_);
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : net.params_) {
    const std::string key = stored_name(name, aliases, [&](const std::string& k) { return r.has(k); });
    const io::CheckpointTensor& info = r.info(key);
    if (info.dtype == io::DType::F32 && t.device().is_cpu() && t.is_contiguous()) {
      r.read_into(key, t.data_ptr());  // straight into the parameter
    } else {
      const Tensor stored = torch::empty(info.shape, torch_dtype(info.dtype, path, key));
      r.read_into(key, stored.data_ptr());
      t.copy_(stored);
    }
    require_finite(t, path, key);
  }
  net.metadata_ = r.metadata();
  return net;
}

void Mast3rNet::save(const std::string& path, const std::map<std::string, std::string>& extra_metadata) const {
  std::map<std::string, std::string> meta = extra_metadata;
  meta["model"] = config_.constructor_string();
  std::vector<std::pair<std::string, Tensor>> out = params_;
  for (const auto& [alias, canon] : parameter_aliases(config_)) out.emplace_back(alias, w(canon));  // as the reference stores them
  write_safetensors_tensors(path, out, meta);
}

// ---------------------------------------------------------------------------------------------
// Forward pass. Shapes: tokens (B,N,C); attention heads (B,h,N,d); positions (B,N,2) = (y, x).
namespace {

// On (B,N,C) tokens as one (B*N,C) matrix product: libtorch's 3-D linear path was 1.7x slower
// here than addmm on the flattened rows (0.048 vs 0.028 s for a 768x1024 by 1024x3072 product).
Tensor linear(const Tensor& x, const Tensor& w, const Tensor& b) {
  if (x.dim() == 2) return torch::addmm(b, x, w.t());
  std::vector<int64_t> shape = x.sizes().vec();
  shape.back() = w.size(0);
  return torch::addmm(b, x.reshape({-1, x.size(-1)}), w.t()).view(shape);
}

// RoPE2D as the reference's pure-PyTorch path: each head's features split into a y half and an x
// half; each half rotated in pairs (first quarter with the second) by angle pos * base^(-2i/D).
// The per-token cos/sin are gathered once per position grid and head size, and reused by every
// block (the reference gathers them in each call; the values are the same). The rotation is folded
// into the tables: out = x * cos + swap(x) * sin', where swap exchanges the quarters of each half and
// sin' carries the rotation's sign, so one call is a cat and two passes instead of twelve ops. For a
// query the attention scale is folded in too (exact for head size 64, where it is 1/8).
class Rope2d {
 public:
  Rope2d(const Tensor& pos, int64_t head_dim, double base, torch::ScalarType dtype) {
    const int64_t D = head_dim / 2;
    const int64_t seq = pos.max().item<int64_t>() + 1;
    const auto fopt = torch::TensorOptions().dtype(torch::kFloat32).device(pos.device());
    const Tensor inv_freq = 1.0 / torch::pow(base, torch::arange(0, D, 2, fopt) / double(D));
    const Tensor t = torch::arange(seq, fopt);
    const Tensor freqs = torch::outer(t, inv_freq).to(dtype);  // (seq, D/4)
    const Tensor cos = torch::cat({freqs.cos(), freqs.cos()}, -1), sin = torch::cat({-freqs.sin(), freqs.sin()}, -1);
    auto gather = [&](const Tensor& table) {  // (B,1,N,head_dim): the y half's values, then the x half's
      return torch::cat({F::embedding(pos.select(2, 0), table), F::embedding(pos.select(2, 1), table)}, -1).unsqueeze(1);
    };
    cos_ = gather(cos);
    sin_ = gather(sin);
    const double scale = 1.0 / std::sqrt(double(head_dim));
    qcos_ = cos_ * scale;
    qsin_ = sin_ * scale;
  }
  // tokens (B,h,N,head_dim); a query comes back multiplied by the attention scale.
  Tensor operator()(const Tensor& tokens, bool query) const {
    const int64_t q = tokens.size(-1) / 4;
    const Tensor swapped = torch::cat({tokens.narrow(-1, q, q), tokens.narrow(-1, 0, q), tokens.narrow(-1, 3 * q, q),
                                       tokens.narrow(-1, 2 * q, q)}, -1);
    return torch::addcmul(tokens * (query ? qcos_ : cos_), swapped, query ? qsin_ : sin_);
  }

 private:
  Tensor cos_, sin_, qcos_, qsin_;  // (B,1,N,head_dim)
};

Tensor split_heads(const Tensor& x, int64_t heads) {
  return x.reshape({x.size(0), x.size(1), heads, x.size(2) / heads}).permute({0, 2, 1, 3});
}
Tensor merge_heads(const Tensor& x) {
  return x.permute({0, 2, 1, 3}).reshape({x.size(0), x.size(2), x.size(1) * x.size(3)});
}

// Softmax attention of q (B,h,N,d), already scaled, over k, v (B,h,M,d); returns (B,N,h*d).
// In inference on the CPU it goes one head at a time: that head's N x M scores (2.4 MB at 768 tokens)
// stay in cache through the product, the softmax (in place) and the product with v, which is written
// straight into the merged-heads layout; the heads' strided views go to BLAS as they are. All heads
// at once stream 2 x 16 x 768 x 768 floats (75 MB) through memory three times and copy q, k, v and
// the output between layouts. With gradients (training) or on a GPU it is the plain composition.
Tensor attend(const Tensor& q, const Tensor& k, const Tensor& v) {
  const bool grad = torch::GradMode::is_enabled() && (q.requires_grad() || k.requires_grad() || v.requires_grad());
  if (grad || !q.device().is_cpu())
    return merge_heads(torch::matmul(torch::softmax(torch::matmul(q, k.transpose(-2, -1)), -1), v));
  const int64_t B = q.size(0), H = q.size(1), N = q.size(2), M = k.size(2), d = q.size(3);
  Tensor out = torch::empty({B, N, H, d}, q.options());
  Tensor scores = torch::empty({N, M}, q.options());
  for (int64_t b = 0; b < B; ++b) {
    for (int64_t h = 0; h < H; ++h) {
      at::mm_out(scores, q[b][h], k[b][h].t());
      at::_softmax_out(scores, scores, -1, false);  // in place: each row is read before it is written
      Tensor o = out[b].select(1, h);
      at::mm_out(o, scores, v[b][h]);
    }
  }
  return out.view({B, N, H * d});
}

}  // namespace

Tensor Mast3rNet::encode(const Tensor& img, Tensor& pos) const {
  if (img.dim() != 4 || img.size(1) != 3 || img.size(2) % config_.patch_size || img.size(3) % config_.patch_size)
    fail("model input must be (B,3,H,W) with H and W multiples of " + std::to_string(config_.patch_size));
  const Tensor x0 = torch::conv2d(img, w("patch_embed.proj.weight"), w("patch_embed.proj.bias"), config_.patch_size);
  const int64_t B = x0.size(0), h = x0.size(2), wd = x0.size(3);
  Tensor x = x0.flatten(2).transpose(1, 2);
  const auto iopt = torch::TensorOptions().dtype(torch::kLong).device(img.device());
  const Tensor ys = torch::arange(h, iopt).repeat_interleave(wd), xs = torch::arange(wd, iopt).repeat({h});
  pos = torch::stack({ys, xs}, -1).unsqueeze(0).expand({B, h * wd, 2});
  const int64_t E = config_.enc_embed_dim;
  const Rope2d rope(pos, E / config_.enc_num_heads, config_.rope_freq, x.scalar_type());
  for (int i = 0; i < config_.enc_depth; ++i) {
    const std::string p = "enc_blocks." + std::to_string(i) + ".";
    const Tensor y = torch::layer_norm(x, {E}, w(p + "norm1.weight"), w(p + "norm1.bias"), 1e-6);
    const Tensor qkv = linear(y, w(p + "attn.qkv.weight"), w(p + "attn.qkv.bias"))
                           .reshape({B, x.size(1), 3, config_.enc_num_heads, E / config_.enc_num_heads})
                           .permute({2, 0, 3, 1, 4});
    x = x + linear(attend(rope(qkv[0], true), rope(qkv[1], false), qkv[2]), w(p + "attn.proj.weight"), w(p + "attn.proj.bias"));
    const Tensor z = torch::layer_norm(x, {E}, w(p + "norm2.weight"), w(p + "norm2.bias"), 1e-6);
    x = x + linear(torch::gelu(linear(z, w(p + "mlp.fc1.weight"), w(p + "mlp.fc1.bias"))), w(p + "mlp.fc2.weight"),
                   w(p + "mlp.fc2.bias"));
  }
  return torch::layer_norm(x, {E}, w("enc_norm.weight"), w("enc_norm.bias"), 1e-6);
}

namespace {
// Adds the seconds since the last call to *slot (no-op without timings). CPU work is synchronous.
struct StageClock {
  std::chrono::steady_clock::time_point t = std::chrono::steady_clock::now();
  void lap(double* slot) {
    const auto now = std::chrono::steady_clock::now();
    if (slot) *slot += std::chrono::duration<double>(now - t).count();
    t = now;
  }
};
}  // namespace

PairOutput Mast3rNet::forward(const Tensor& img1_in, const Tensor& img2_in, ForwardTimings* timings) const {
  StageClock clock;
  const Tensor img1 = img1_in.to(device_, torch::kFloat32), img2 = img2_in.to(device_, torch::kFloat32);
  if (img1.size(0) != img2.size(0)) fail("model input: both views need the same batch size");
  PairOutput out;
  Tensor pos1, pos2;
  if (img1.sizes() == img2.sizes()) {  // as the reference: one pass over both, products twice as tall
    Tensor pos;
    const Tensor enc = encode(torch::cat({img1, img2}), pos);
    const int64_t B = img1.size(0);
    out.enc1 = enc.narrow(0, 0, B);
    out.enc2 = enc.narrow(0, B, B);
    pos1 = pos.narrow(0, 0, B);
    pos2 = pos.narrow(0, B, B);
  } else {
    out.enc1 = encode(img1, pos1);
    out.enc2 = encode(img2, pos2);
  }
  clock.lap(timings ? &timings->encoder : nullptr);
  const int64_t D = config_.dec_embed_dim, heads = config_.dec_num_heads;
  const Rope2d rope1(pos1, D / heads, config_.rope_freq, out.enc1.scalar_type()),
      rope2(pos2, D / heads, config_.rope_freq, out.enc2.scalar_type());
  // dec[k] for k = 0 (encoder tokens) .. dec_depth (last block, after dec_norm): the DPT hooks index it.
  std::vector<Tensor> dec1{out.enc1}, dec2{out.enc2};
  Tensor f1 = linear(out.enc1, w("decoder_embed.weight"), w("decoder_embed.bias"));
  Tensor f2 = linear(out.enc2, w("decoder_embed.weight"), w("decoder_embed.bias"));
  auto block = [&](const std::string& p, const Tensor& x0, const Tensor& y, const Rope2d& xrope, const Rope2d& yrope) {
    auto ln = [&](const Tensor& t, const std::string& n) {
      return torch::layer_norm(t, {D}, w(p + n + ".weight"), w(p + n + ".bias"), 1e-6);
    };
    Tensor x = x0;
    const Tensor a = ln(x, "norm1");
    const Tensor qkv = linear(a, w(p + "attn.qkv.weight"), w(p + "attn.qkv.bias"))
                           .reshape({x.size(0), x.size(1), 3, heads, D / heads})
                           .permute({2, 0, 3, 1, 4});
    x = x + linear(attend(xrope(qkv[0], true), xrope(qkv[1], false), qkv[2]),
                   w(p + "attn.proj.weight"), w(p + "attn.proj.bias"));
    const Tensor yn = ln(y, "norm_y"), xn = ln(x, "norm2");
    const Tensor q = split_heads(linear(xn, w(p + "cross_attn.projq.weight"), w(p + "cross_attn.projq.bias")), heads);
    const Tensor k = split_heads(linear(yn, w(p + "cross_attn.projk.weight"), w(p + "cross_attn.projk.bias")), heads);
    const Tensor v = split_heads(linear(yn, w(p + "cross_attn.projv.weight"), w(p + "cross_attn.projv.bias")), heads);
    x = x + linear(attend(xrope(q, true), yrope(k, false), v), w(p + "cross_attn.proj.weight"),
                   w(p + "cross_attn.proj.bias"));
    const Tensor m = ln(x, "norm3");
    return x + linear(torch::gelu(linear(m, w(p + "mlp.fc1.weight"), w(p + "mlp.fc1.bias"))), w(p + "mlp.fc2.weight"),
                      w(p + "mlp.fc2.bias"));
  };
  for (int i = 0; i < config_.dec_depth; ++i) {
    const std::string s = std::to_string(i) + ".";
    const Tensor n1 = block("dec_blocks." + s, f1, f2, rope1, rope2);
    const Tensor n2 = block("dec_blocks2." + s, f2, f1, rope2, rope1);
    f1 = n1;
    f2 = n2;
    dec1.push_back(f1);
    dec2.push_back(f2);
  }
  dec1.back() = torch::layer_norm(dec1.back(), {D}, w("dec_norm.weight"), w("dec_norm.bias"), 1e-6);
  dec2.back() = torch::layer_norm(dec2.back(), {D}, w("dec_norm.weight"), w("dec_norm.bias"), 1e-6);
  clock.lap(timings ? &timings->decoder : nullptr);
  out.view1 = head(dec1, 1, img1.size(2), img1.size(3), timings);
  out.view2 = head(dec2, 2, img2.size(2), img2.size(3), timings);
  return out;
}

ViewOutput Mast3rNet::head(const std::vector<Tensor>& dec, int h, int64_t H, int64_t W, ForwardTimings* timings) const {
  StageClock clock;
  const std::string p = "downstream_head" + std::to_string(h) + ".";
  const std::string d = p + "dpt.";
  const int64_t P = config_.patch_size, nh = H / P, nw = W / P, B = dec[0].size(0);
  auto conv = [&](const Tensor& x, const std::string& n, int64_t stride = 1, int64_t pad = 0, bool bias = true) {
    return torch::conv2d(x, w(n + ".weight"), bias ? w(n + ".bias") : Tensor(), stride, pad);
  };
  auto up2 = [](const Tensor& x) {
    return F::interpolate(x, F::InterpolateFuncOptions()
                                 .scale_factor(std::vector<double>{2.0, 2.0})
                                 .mode(torch::kBilinear)
                                 .align_corners(true));
  };
  // DPT: four hooked layers -> image-like maps at strides 4, 8, 16, 32 -> fused coarse to fine.
  const auto hooks = config_.dpt_hooks();
  std::vector<Tensor> layers;
  for (int k = 0; k < 4; ++k) {
    const Tensor t = dec[size_t(hooks[size_t(k)])];
    Tensor x = t.transpose(1, 2).reshape({B, t.size(2), nh, nw});
    const std::string a = d + "act_postprocess." + std::to_string(k) + ".";
    x = conv(x, a + "0");
    if (k == 0) x = torch::conv_transpose2d(x, w(a + "1.weight"), w(a + "1.bias"), 4);
    if (k == 1) x = torch::conv_transpose2d(x, w(a + "1.weight"), w(a + "1.bias"), 2);
    if (k == 3) x = conv(x, a + "1", 2, 1);
    layers.push_back(conv(x, d + "scratch.layer" + std::to_string(k + 1) + "_rn", 1, 1, false));
  }
  auto rcu = [&](const Tensor& x, const std::string& n) {
    Tensor o = conv(torch::relu(x), n + ".conv1", 1, 1);
    o = conv(torch::relu(o), n + ".conv2", 1, 1);
    return o + x;
  };
  auto fuse = [&](int k, const Tensor& x, const Tensor* skip) {
    const std::string r = d + "scratch.refinenet" + std::to_string(k);
    Tensor o = x;
    if (skip) o = o + rcu(*skip, r + ".resConfUnit1");
    o = rcu(o, r + ".resConfUnit2");
    return conv(up2(o), r + ".out_conv");
  };
  Tensor path = fuse(4, layers[3], nullptr);
  path = path.index({torch::indexing::Slice(), torch::indexing::Slice(), torch::indexing::Slice(0, layers[2].size(2)),
                     torch::indexing::Slice(0, layers[2].size(3))});
  path = fuse(3, path, &layers[2]);
  path = fuse(2, path, &layers[1]);
  path = fuse(1, path, &layers[0]);
  Tensor out = conv(path, d + "head.0", 1, 1);
  out = conv(torch::relu(conv(up2(out), d + "head.2", 1, 1)), d + "head.4");  // (B, 3+conf, H, W)
  clock.lap(timings ? &timings->dpt : nullptr);
  if (config_.desc_dim > 0) {
    // Local features from [encoder tokens, last decoder tokens], one patch per token (pixel shuffle).
    const Tensor cat = torch::cat({dec.front(), dec.back()}, -1);
    const Tensor hid = torch::gelu(linear(cat, w(p + "head_local_features.fc1.weight"), w(p + "head_local_features.fc1.bias")));
    const Tensor lf = linear(hid, w(p + "head_local_features.fc2.weight"), w(p + "head_local_features.fc2.bias"));
    out = torch::cat({out, F::pixel_shuffle(lf.transpose(1, 2).reshape({B, -1, nh, nw}), P)}, 1);
  }
  clock.lap(timings ? &timings->local_features : nullptr);
  const Tensor fmap = out.permute({0, 2, 3, 1});
  ViewOutput v;
  const Tensor xyz = fmap.slice(-1, 0, 3);
  if (config_.depth_mode.mode == "linear") {
    v.pts3d = xyz;
  } else {
    const Tensor dist = xyz.norm(2, -1, true);
    const Tensor dir = xyz / dist.clamp_min(1e-8);
    v.pts3d = config_.depth_mode.mode == "exp" ? dir * torch::expm1(dist) : dir * dist.square();
  }
  auto reg_conf = [](const Tensor& x, const RegressionMode& m) {
    if (m.mode == "sigmoid") return (m.vmax - m.vmin) * torch::sigmoid(x) + m.vmin;
    return m.vmin + (std::isinf(m.vmax) ? x.exp() : x.exp().clamp_max(m.vmax - m.vmin));
  };
  int64_t c = 3;
  if (config_.has_conf) v.conf = reg_conf(fmap.select(-1, c++), config_.conf_mode);
  if (config_.desc_dim > 0) {
    const Tensor desc = fmap.slice(-1, c, c + config_.desc_dim);
    v.desc = desc / desc.norm(2, -1, true);
    c += config_.desc_dim;
    v.desc_conf = config_.two_confs ? reg_conf(fmap.select(-1, c), config_.desc_conf_mode) : v.conf.clone();
  }
  return v;
}

}  // namespace skyreg::model
