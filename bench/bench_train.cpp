// Training speed of the native network on this machine's CPU: optimiser steps per second (forward
// of both views, the confidence loss, backward, AdamW) for the tiny configuration at the CPU
// training size and at the paper's, and for the official configuration. Random weights, inputs and
// targets: the arithmetic is the same as with real data. Every core.
#include <sys/resource.h>

#include <chrono>
#include <cstdio>

#include "skyreg/model/mast3r.hpp"
#include "skyreg/model/runner.hpp"
#include "skyreg/train/trainer.hpp"

using namespace skyreg;
using Clock = std::chrono::steady_clock;

namespace {
double peak_rss_gb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0 / 1024.0;
}

void run(const char* name, const model::Mast3rConfig& cfg, int batch, int qh, int qw, int rh, int rw, int steps) {
  model::Mast3rNet net(cfg);
  std::vector<torch::Tensor> params;
  for (const auto& [n, t] : net.parameters())
    if (n != "mask_token") params.push_back(t.set_requires_grad(true));
  torch::optim::AdamW opt(params, torch::optim::AdamWOptions(1e-4).betas({0.9, 0.95}).weight_decay(0.05));
  const torch::Tensor q = torch::rand({batch, 3, qh, qw}) * 2 - 1, r = torch::rand({batch, 3, rh, rw}) * 2 - 1;
  const torch::Tensor gq = torch::randn({batch, qh, qw, 3}) + torch::tensor({0.f, 0.f, 5.f}),
                      gr = torch::randn({batch, rh, rw, 3}) + torch::tensor({0.f, 0.f, 5.f});
  const torch::Tensor vq = torch::ones({batch, qh, qw}, torch::kBool), vr = torch::ones({batch, rh, rw}, torch::kBool);
  auto step = [&] {
    opt.zero_grad();
    const model::PairOutput y = net.forward(r, q);
    const auto l = train::confidence_loss(y.view1.pts3d, y.view1.conf, gr, vr, y.view2.pts3d, y.view2.conf, gq, vq, 0.2);
    l.loss.backward();
    opt.step();
  };
  step();  // warm-up: allocator, optimiser state
  const auto t = Clock::now();
  for (int s = 0; s < steps; ++s) step();
  const double dt = std::chrono::duration<double>(Clock::now() - t).count() / steps;
  std::printf("%-40s batch %d, query %dx%d, reference %dx%d: %.3f s/step = %.2f steps/s (%.1f pairs/s), peak RSS %.1f GB\n",
              name, batch, qw, qh, rw, rh, dt, 1 / dt, batch / dt, peak_rss_gb());
  std::fflush(stdout);
}
}  // namespace

int main(int argc, char** argv) {
  model::set_torch_threads(0);
  const bool quick = argc > 1 && std::string(argv[1]) == "--quick";
  std::printf("torch threads %d\n", torch::get_num_threads());
  const model::Mast3rConfig tiny = model::preset_config("tiny");
  run("tiny (skyreg train --size 128)", tiny, 4, 96, 128, 128, 128, 20);
  if (quick) return 0;
  run("tiny, paper resolution (--size 512)", tiny, 1, 384, 512, 512, 512, 3);
  run("official (688.6 M parameters), 224x224", model::preset_config("official"), 1, 224, 224, 224, 224, 2);
  return 0;
}
