#include "skyreg/model/runner.hpp"

#include <chrono>

#include "skyreg/core/error.hpp"
#include "skyreg/core/timing.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/model/mast3r.hpp"
#include "skyreg/model/tensor_io.hpp"

namespace skyreg::model {

namespace {
}  // namespace

RunReport run_on_tensors(const std::string& weights, const std::string& inputs, const std::string& out,
                         const std::string& device) {
  RunReport r;
  auto t0 = std::chrono::steady_clock::now();
  const Mast3rNet net = Mast3rNet::load(weights, parse_device(device));
  const SafetensorsTensors in = read_safetensors_tensors(inputs);
  r.load_s = seconds_since(t0);
  for (const char* k : {"img1", "img2"})
    if (!in.tensors.count(k)) fail(inputs, std::string("no tensor '") + k + "' (normalised (B,3,H,W) images)");
  const torch::Tensor img1 = in.tensors.at("img1"), img2 = in.tensors.at("img2");
  for (const torch::Tensor* t : {&img1, &img2})
    if (t->dim() != 4 || t->size(1) != 3 || t->size(2) % 16 || t->size(3) % 16 || !t->is_floating_point())
      fail(inputs, "img1 and img2 must be float (B,3,H,W) with H and W multiples of 16");
  if (img1.size(0) != img2.size(0)) fail(inputs, "img1 and img2 must have the same batch size");
  r.shape1 = img1.sizes().vec();
  r.shape2 = img2.sizes().vec();
  t0 = std::chrono::steady_clock::now();
  PairOutput o;
  {
    torch::InferenceMode guard;
    o = net.forward(img1, img2);
  }
  r.forward_s = seconds_since(t0);
  std::vector<std::pair<std::string, torch::Tensor>> t{{"enc1", o.enc1}, {"enc2", o.enc2}, {"view1.pts3d", o.view1.pts3d}};
  auto add = [&](const std::string& name, const torch::Tensor& x) {
    if (x.defined()) t.emplace_back(name, x);
  };
  add("view1.conf", o.view1.conf);
  add("view1.desc", o.view1.desc);
  add("view1.desc_conf", o.view1.desc_conf);
  add("view2.pts3d_in_other_view", o.view2.pts3d);
  add("view2.conf", o.view2.conf);
  add("view2.desc", o.view2.desc);
  add("view2.desc_conf", o.view2.desc_conf);
  write_safetensors_tensors(out, t, {{"model", net.config().constructor_string()}, {"weights", weights}});
  return r;
}

}  // namespace skyreg::model
