// The learned backbones: the native MASt3R network and TorchScript modules, behind recon::Backbone.
#include <torch/script.h>

#include <sstream>
#include <thread>

#include "skyreg/core/error.hpp"
#include "skyreg/model/backbones.hpp"
#include "skyreg/model/preprocess.hpp"
#include "skyreg/model/runner.hpp"
#include "skyreg/recon/pointmaps.hpp"

namespace skyreg::model {

void set_torch_threads(int threads) {
  install_caching_cpu_allocator();
  const int n = threads > 0 ? threads : int(std::max(1u, std::thread::hardware_concurrency()));
  if (torch::get_num_threads() != n) torch::set_num_threads(n);
}

namespace {

struct BackboneOptions {
  std::string weights, device = "cpu";
  int size = 0, threads = 0;  // size 0: the checkpoint's training size (metadata train_long_side), else 512
};

// "key=value,..." (mast3r) or "FILE[,key=value...]" (torchscript: the first item is the file).
BackboneOptions parse_options(const std::string& spec, const std::string& backbone, bool file_first) {
  BackboneOptions o;
  std::stringstream ss(spec);
  bool first = true;
  for (std::string kv; std::getline(ss, kv, ','); first = false) {
    if (first && file_first) {
      o.weights = kv;
      continue;
    }
    const auto eq = kv.find('=');
    if (eq == std::string::npos) fail(backbone + " backbone: option '" + kv + "' must look like key=value");
    const std::string k = kv.substr(0, eq), v = kv.substr(eq + 1);
    try {
      if (k == "weights") o.weights = v;
      else if (k == "device") o.device = v;
      else if (k == "size") o.size = std::stoi(v);
      else if (k == "threads") o.threads = std::stoi(v);
      else fail(backbone + " backbone: unknown option '" + k + "' (weights, device, size, threads)");
    } catch (const std::logic_error&) {
      fail(backbone + " backbone: option '" + kv + "' needs a number");
    }
  }
  if (o.weights.empty())
    fail(backbone == "mast3r" ? "the mast3r backbone needs weights: --backbone mast3r --weights W.safetensors (or W.pth)"
                              : "the torchscript backbone needs a file: --backbone torchscript:MODEL.pt");
  if (o.size != 0 && (o.size < 16 || o.size % 16 || o.size > 4096))
    fail(backbone + " backbone: size must be a multiple of 16 up to 4096");
  return o;
}

// (1,H,W,3) points + (1,H,W) confidences of both views -> recon::PointMaps on the original pixels.
recon::PointMaps to_pointmaps(const torch::Tensor& ref_pts, const torch::Tensor& ref_conf, const torch::Tensor& q_pts,
                              const torch::Tensor& q_conf, const NetworkImage& ref, const NetworkImage& query) {
  auto check = [](const torch::Tensor& t, int64_t dims, const NetworkImage& im, const char* what) {
    if (!t.defined() || t.dim() != dims || t.size(0) != 1 || t.size(1) != im.tensor.size(2) ||
        t.size(2) != im.tensor.size(3) || (dims == 4 && t.size(3) != 3))
      fail(std::string("backbone output ") + what + " has the wrong shape (expected (1,H,W" + (dims == 4 ? ",3)" : ")") +
           " at the network's input size)");
  };
  check(ref_pts, 4, ref, "reference points");
  check(q_pts, 4, query, "query points");
  check(ref_conf, 3, ref, "reference confidence");
  check(q_conf, 3, query, "query confidence");
  recon::PointMaps p;
  p.ref_width = ref.width;
  p.ref_height = ref.height;
  p.query_width = query.width;
  p.query_height = query.height;
  auto fill = [](const torch::Tensor& pts, const torch::Tensor& conf, const NetworkImage& im,
                 std::vector<Eigen::Vector3f>& points, std::vector<float>& confs) {
    const std::vector<float> x = to_original_pixels(torch::cat({pts[0], conf[0].unsqueeze(-1)}, -1), im);
    points.resize(size_t(im.width) * im.height);
    confs.resize(points.size());
    for (size_t i = 0; i < points.size(); ++i) {
      points[i] = Eigen::Vector3f(x[4 * i], x[4 * i + 1], x[4 * i + 2]);
      confs[i] = std::isfinite(x[4 * i + 3]) ? x[4 * i + 3] : 0.0f;
    }
  };
  fill(ref_pts, ref_conf, ref, p.ref_points, p.ref_conf);
  fill(q_pts, q_conf, query, p.query_points, p.query_conf);
  return p;
}

// What both learned backbones do first: the reference and query images as the network takes them,
// with torch's threads set (inference mode is the caller's, held for the whole prediction).
std::pair<NetworkImage, NetworkImage> prepare_pair(const recon::BackboneInput& in, const BackboneOptions& o,
                                                   const char* backbone) {
  if (!in.reference) fail(std::string("the ") + backbone + " backbone needs a reference image");
  set_torch_threads(o.threads);
  const int size = o.size > 0 ? o.size : 512;
  return {prepare_image(in.reference->bgr, size), prepare_image(in.query_bgr, size)};
}

// The checkpoint's training input size when it recorded one (skyreg train does), else 512.
int default_size(const Mast3rNet& net) {
  const auto it = net.metadata().find("train_long_side");
  if (it == net.metadata().end()) return 512;
  try {
    const int s = std::stoi(it->second);
    if (s >= 16 && s % 16 == 0 && s <= 4096) return s;
  } catch (const std::logic_error&) {
  }
  return 512;
}

class Mast3rBackbone : public recon::Backbone {
 public:
  Mast3rBackbone(const BackboneOptions& o, std::shared_ptr<const Mast3rNet> net) : o_(o), net_(std::move(net)) {
    if (o_.size == 0) o_.size = default_size(*net_);
  }
  std::string name() const override { return "mast3r"; }
  recon::PointMaps predict(const recon::BackboneInput& in) const override {
    torch::InferenceMode guard;
    auto [ref, query] = prepare_pair(in, o_, "mast3r");
    // view 1 is the reference: both point maps come out in its camera frame (X^{r,r}, X^{q,r}).
    const PairOutput out = net_->forward(ref.tensor.to(net_->device()), query.tensor.to(net_->device()));
    if (!out.view1.conf.defined()) fail(o_.weights, "the network has no confidence output (conf_mode=None)");
    recon::PointMaps p = to_pointmaps(out.view1.pts3d.cpu(), out.view1.conf.cpu(), out.view2.pts3d.cpu(),
                                      out.view2.conf.cpu(), ref, query);
    if (out.view1.desc.defined() && out.view2.desc.defined()) {  // the local-feature head (mast3r-pnp)
      p.ref_desc = descriptor_map(out.view1.desc, ref);
      p.query_desc = descriptor_map(out.view2.desc, query);
    }
    return p;
  }

 private:
  // (1,h,w,D) descriptors at the network's resolution, placed on the original image's pixels.
  static recon::DescriptorMap descriptor_map(const torch::Tensor& desc, const NetworkImage& im) {
    const torch::Tensor d = desc[0].to(torch::kCPU, torch::kFloat32).contiguous();
    recon::DescriptorMap m;
    m.height = int(d.size(0));
    m.width = int(d.size(1));
    m.dim = int(d.size(2));
    m.values.assign(d.data_ptr<float>(), d.data_ptr<float>() + d.numel());
    m.step_x = 1 / im.scale_x;
    m.step_y = 1 / im.scale_y;
    m.offset_x = (im.crop_x + 0.5) / im.scale_x - 0.5;
    m.offset_y = (im.crop_y + 0.5) / im.scale_y - 0.5;
    return m;
  }

  BackboneOptions o_;
  std::shared_ptr<const Mast3rNet> net_;
};

class TorchScriptBackbone : public recon::Backbone {
 public:
  explicit TorchScriptBackbone(const BackboneOptions& o) : o_(o), device_(parse_device(o.device)) {
    try {
      module_ = torch::jit::load(o.weights, device_);
    } catch (const c10::Error& e) {
      const std::string what = e.what_without_backtrace();
      fail(o.weights, "not a loadable TorchScript module (" + what.substr(0, what.find('\n')) + ")");
    }
    module_.eval();
  }
  std::string name() const override { return "torchscript"; }
  recon::PointMaps predict(const recon::BackboneInput& in) const override {
    torch::InferenceMode guard;
    const auto [ref, query] = prepare_pair(in, o_, "torchscript");
    c10::IValue r;
    try {
      r = const_cast<torch::jit::Module&>(module_).forward({ref.tensor.to(device_), query.tensor.to(device_)});
    } catch (const c10::Error& e) {
      const std::string what = e.what_without_backtrace();
      fail(o_.weights, "forward(img1, img2) failed: " + what.substr(0, what.find('\n')));
    }
    torch::Tensor p1, c1, p2, c2;
    if (r.isTuple() && r.toTuple()->elements().size() == 4) {
      const auto& e = r.toTuple()->elements();
      if (!e[0].isTensor() || !e[1].isTensor() || !e[2].isTensor() || !e[3].isTensor())
        fail(o_.weights, "forward() must return four tensors");
      p1 = e[0].toTensor(), c1 = e[1].toTensor(), p2 = e[2].toTensor(), c2 = e[3].toTensor();
    } else if (r.isGenericDict()) {
      auto get = [&](const char* k) {
        const auto d = r.toGenericDict();
        const auto it = d.find(std::string(k));
        if (it == d.end() || !it->value().isTensor()) fail(o_.weights, std::string("forward() returned no tensor '") + k + "'");
        return it->value().toTensor();
      };
      p1 = get("view1.pts3d"), c1 = get("view1.conf"), p2 = get("view2.pts3d_in_other_view"), c2 = get("view2.conf");
    } else {
      fail(o_.weights, "forward() must return (pts3d_1, conf_1, pts3d_2_in_1, conf_2) or a Dict of them");
    }
    return to_pointmaps(p1.to(torch::kFloat32), c1.to(torch::kFloat32), p2.to(torch::kFloat32), c2.to(torch::kFloat32),
                        ref, query);
  }

 private:
  BackboneOptions o_;
  torch::Device device_;
  torch::jit::Module module_;
};

}  // namespace

std::unique_ptr<recon::Backbone> make_mast3r_backbone(std::shared_ptr<const Mast3rNet> net, int size, int threads) {
  BackboneOptions o;
  o.weights = "(in memory)";
  o.size = size;
  o.threads = threads;
  return std::make_unique<Mast3rBackbone>(o, std::move(net));
}

void register_model_backbones() {
  recon::register_backbone("mast3r", [](const std::string& spec) -> std::unique_ptr<recon::Backbone> {
    const BackboneOptions o = parse_options(spec, "mast3r", false);
    return std::make_unique<Mast3rBackbone>(o, std::make_shared<const Mast3rNet>(Mast3rNet::load(o.weights, parse_device(o.device))));
  });
  recon::register_backbone("torchscript", [](const std::string& spec) -> std::unique_ptr<recon::Backbone> {
    return std::make_unique<TorchScriptBackbone>(parse_options(spec, "torchscript", true));
  });
}

}  // namespace skyreg::model
