// gpu_check: the network and one data-parallel training step on one device, for scripts/gpu-check.sh
// (a device machine has a CUDA libtorch but none of the registration modules' libraries, so this
// program needs only the network, the loss and the process group). Each check prints one JSON line.
//
//   gpu_check parity DIR [--device D]           fixture DIR/{weights,io}.safetensors against the
//                                               reference outputs it holds (TF32 off on a GPU)
//   gpu_check time [--device D] [--config C] [--repeats N] [--height H --width W]
//                                               a pair at float32, then bfloat16 autocast (GPU)
//   gpu_check train [--device D] [--config C] [--steps N]
//                                               AdamW steps; ranks from RANK / WORLD_SIZE, backend from
//                                               SKYREG_DIST_BACKEND; checks that every rank ends with
//                                               rank 0's weights
// Exit status 0 when the check passed, 1 when it failed, 2 on bad arguments.
#include <ATen/autocast_mode.h>
#include <torch/cuda.h>
#include <torch/torch.h>
#include <torch/version.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>

#include "../src/train/distributed.hpp"
#include "skyreg/core/timing.hpp"
#include "skyreg/model/mast3r.hpp"
#include "skyreg/model/tensor_io.hpp"
#include "skyreg/train/trainer.hpp"

using namespace skyreg;
using torch::Tensor;

namespace {

struct Args {
  std::string check, dir, device = "cpu", config = "official";
  int repeats = 10, steps = 2, height = 384, width = 512;
};

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr, "gpu_check: %s\nusage: gpu_check parity DIR | time | train [--device D] [--config tiny|official] "
               "[--repeats N] [--steps N] [--height H] [--width W]\n", why.c_str());
  std::exit(2);
}

Args parse(int argc, char** argv) {
  if (argc < 2) usage("no check named");
  Args a;
  a.check = argv[1];
  int i = 2;
  if (a.check == "parity") {
    if (argc < 3) usage("parity needs the fixture folder");
    a.dir = argv[i++];
  } else if (a.check != "time" && a.check != "train") {
    usage("unknown check '" + a.check + "'");
  }
  for (; i < argc; ++i) {
    const std::string k = argv[i];
    if (i + 1 >= argc) usage(k + " needs a value");
    const std::string v = argv[++i];
    auto num = [&] {
      try {
        return std::stoi(v);
      } catch (const std::exception&) {
        usage(k + " needs a number, not '" + v + "'");
      }
    };
    if (k == "--device") a.device = v;
    else if (k == "--config") a.config = v;
    else if (k == "--repeats") a.repeats = num();
    else if (k == "--steps") a.steps = num();
    else if (k == "--height") a.height = num();
    else if (k == "--width") a.width = num();
    else usage("unknown option " + k);
  }
  return a;
}

void sync(const torch::Device& d) {
  if (d.is_cuda()) torch::cuda::synchronize();
}

// bfloat16 autocast on the device's type, in the API of either libtorch generation.
void autocast(const torch::Device& d, bool on) {
#if TORCH_VERSION_MAJOR >= 2
  at::autocast::set_autocast_dtype(d.type(), at::kBFloat16);
  at::autocast::set_autocast_enabled(d.type(), on);
#else
  if (d.is_cuda()) {
    at::autocast::set_autocast_gpu_dtype(at::kBFloat16);
    at::autocast::set_enabled(on);
  }
#endif
  if (!on) at::autocast::clear_cache();
}

int parity(const Args& a, const torch::Device& dev) {
  if (dev.is_cuda()) {  // TF32 would round the products to 10-bit mantissas
    at::globalContext().setAllowTF32CuBLAS(false);
    at::globalContext().setAllowTF32CuDNN(false);
  }
  const auto io = model::read_safetensors_tensors(a.dir + "/io.safetensors").tensors;
  const model::Mast3rNet net = model::Mast3rNet::load(a.dir + "/weights.safetensors", dev);
  torch::InferenceMode guard;
  const model::PairOutput o = net.forward(io.at("img1").to(dev), io.at("img2").to(dev));
  const std::map<std::string, Tensor> got = {
      {"enc1", o.enc1}, {"view1.pts3d", o.view1.pts3d}, {"view1.conf", o.view1.conf}, {"view1.desc", o.view1.desc},
      {"view2.pts3d_in_other_view", o.view2.pts3d}, {"view2.conf", o.view2.conf}, {"view2.desc", o.view2.desc}};
  double worst = 0;  // max over outputs of max(|got - want| - 1e-3 |want|)
  std::string report;
  for (const auto& [name, t] : got) {
    const Tensor g = t.to(torch::kCPU, torch::kFloat64), w = io.at(name).to(torch::kFloat64);
    if (g.sizes() != w.sizes()) {
      std::printf("{\"check\":\"parity\",\"ok\":false,\"error\":\"%s has the wrong shape\"}\n", name.c_str());
      return 1;
    }
    const double max_abs = (g - w).abs().max().item<double>();
    worst = std::max(worst, ((g - w).abs() - 1e-3 * w.abs()).max().item<double>());
    char item[128];
    std::snprintf(item, sizeof item, "%s\"%s\":%.3g", report.empty() ? "" : ",", name.c_str(), max_abs);
    report += item;
  }
  const bool ok = worst <= 1e-3;
  std::printf("{\"check\":\"parity\",\"device\":\"%s\",\"ok\":%s,\"max_abs_error\":{%s}}\n", a.device.c_str(),
              ok ? "true" : "false", report.c_str());
  return ok ? 0 : 1;
}

int timing(const Args& a, const torch::Device& dev) {
  const model::Mast3rNet net(model::preset_config(a.config), dev);
  torch::manual_seed(0);
  const Tensor img1 = (torch::rand({1, 3, a.height, a.width}) * 2 - 1).to(dev);
  const Tensor img2 = (torch::rand({1, 3, a.height, a.width}) * 2 - 1).to(dev);
  torch::InferenceMode guard;
  std::string report;
  for (const bool bf16 : {false, true}) {
    if (bf16 && !dev.is_cuda()) continue;  // bfloat16 products are emulated on most CPUs
    autocast(dev, bf16);
    for (int w = 0; w < 3; ++w) (void)net.forward(img1, img2);  // warm-up: kernels, allocator
    sync(dev);
    double best = 1e30, total = 0;
    for (int r = 0; r < a.repeats; ++r) {
      const auto t = std::chrono::steady_clock::now();
      (void)net.forward(img1, img2);
      sync(dev);
      const double s = seconds_since(t);
      best = std::min(best, s), total += s;
    }
    autocast(dev, false);
    char line[256];
    std::snprintf(line, sizeof line, "%s\"%s\":{\"best_ms\":%.2f,\"mean_ms\":%.2f}", report.empty() ? "" : ",",
                  bf16 ? "bf16" : "fp32", 1e3 * best, 1e3 * total / a.repeats);
    report += line;
  }
  std::printf("{\"check\":\"time\",\"device\":\"%s\",\"config\":\"%s\",\"size\":\"%dx%d\",\"repeats\":%d,%s,\"ok\":true}\n",
              a.device.c_str(), a.config.c_str(), a.width, a.height, a.repeats, report.c_str());
  return 0;
}

// Plane-like ground truth for a synthetic pair: view 1 looks at a surface ~10 m away; view 2's points
// are the same surface seen from 1 m to the right, all in view 1's frame.
void synthetic_batch(int64_t H, int64_t W, int seed, Tensor& gt1, Tensor& gt2, Tensor& valid) {
  torch::manual_seed(seed);
  const Tensor v = torch::arange(H).to(torch::kFloat32).view({1, H, 1}).expand({1, H, W});
  const Tensor u = torch::arange(W).to(torch::kFloat32).view({1, 1, W}).expand({1, H, W});
  const Tensor z = 10 + 0.5 * torch::rand({1, H, W});
  const double f = 0.8 * W;
  gt1 = torch::stack({(u - W / 2.0) * z / f, (v - H / 2.0) * z / f, z}, -1);
  gt2 = gt1 + torch::tensor({1.0f, 0.0f, 0.0f});
  valid = torch::ones({1, H, W}, torch::kBool);
}

int train_steps(const Args& a, const torch::Device& dev) {
  const std::unique_ptr<train::DataParallel> dp = train::DataParallel::from_environment();
  const int rank = dp ? dp->rank() : 0, world = dp ? dp->world_size() : 1;
  const char* be = std::getenv("SKYREG_DIST_BACKEND");
  torch::manual_seed(1000 + rank);  // each rank its own initialisation: the broadcast must make them equal
  model::Mast3rNet net(model::preset_config(a.config), dev);
  std::vector<Tensor> params = net.parameter_list();
  for (auto& p : params) p.set_requires_grad(true);
  if (dp) dp->broadcast(params);
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-5));
  Tensor gt1, gt2, valid;
  synthetic_batch(a.height, a.width, 7 + rank, gt1, gt2, valid);
  gt1 = gt1.to(dev), gt2 = gt2.to(dev), valid = valid.to(dev);
  const Tensor img1 = (torch::rand({1, 3, a.height, a.width}) * 2 - 1).to(dev);
  const Tensor img2 = (torch::rand({1, 3, a.height, a.width}) * 2 - 1).to(dev);
  std::string losses;
  double step_s = 0;
  for (int s = 0; s < a.steps; ++s) {
    sync(dev);
    const auto t = std::chrono::steady_clock::now();
    opt.zero_grad();
    const model::PairOutput y = net.forward(img1, img2);
    const train::LossParts l = train::confidence_loss(y.view1.pts3d, y.view1.conf, gt1, valid, y.view2.pts3d,
                                                      y.view2.conf, gt2, valid, 0.2);
    l.loss.backward();
    if (dp) dp->average(train::gradients_of(params));
    opt.step();
    sync(dev);
    if (s > 0) step_s += seconds_since(t);  // the first step also allocates the optimiser's state
    losses += (losses.empty() ? "" : ",") + std::to_string(l.loss.item<double>());
  }
  // Every rank must now hold rank 0's weights: compare a checksum of all parameters.
  torch::NoGradGuard no_grad;
  double sum = 0;
  for (const auto& p : params) sum += p.to(torch::kFloat64).abs().sum().item<double>();
  bool same = true;
  if (dp) {
    std::vector<Tensor> b{torch::tensor({sum}, torch::kFloat64).to(dev)};
    dp->broadcast(b);
    same = std::abs(b[0].item<double>() - sum) <= 1e-9 * std::abs(sum);
  }
  std::printf("{\"check\":\"train\",\"device\":\"%s\",\"config\":\"%s\",\"rank\":%d,\"world\":%d,\"backend\":\"%s\","
              "\"losses\":[%s],\"step_ms\":%.1f,\"weights_equal_rank0\":%s,\"ok\":%s}\n",
              a.device.c_str(), a.config.c_str(), rank, world, dp ? (be && *be ? be : "gloo") : "none", losses.c_str(),
              a.steps > 1 ? 1e3 * step_s / (a.steps - 1) : 0.0, same ? "true" : "false", same ? "true" : "false");
  return same ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  const Args a = parse(argc, argv);
  try {
    const torch::Device dev = model::parse_device(a.device);
    if (a.check == "parity") return parity(a, dev);
    if (a.check == "time") return timing(a, dev);
    return train_steps(a, dev);
  } catch (const std::exception& e) {
    const std::string what = e.what();
    std::fprintf(stderr, "gpu_check %s: %s\n", a.check.c_str(), what.substr(0, what.find('\n')).c_str());
    std::printf("{\"check\":\"%s\",\"ok\":false}\n", a.check.c_str());
    return 1;
  }
}
