// The native MASt3R network on this machine's CPU: latency, peak memory and achieved GFLOP/s of the
// official configuration (ViT-L encoder 24x1024, ViT-B decoder 12x768, random weights) and the tiny
// one on a 512x384 pair, against a plain large matrix product measured in the same run (the
// machine's practical limit). Inference mode, no autograd, every core.
#include <dlfcn.h>
#include <sys/resource.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <thread>

#include <torch/csrc/autograd/profiler_legacy.h>
#include <fstream>
#include "skyreg/model/mast3r.hpp"
#include "skyreg/model/runner.hpp"
#include "skyreg/model/tensor_io.hpp"

using namespace skyreg::model;
using Clock = std::chrono::steady_clock;

namespace {
double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;
}
double secs(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

double matmul_gflops(int n) {
  const torch::Tensor a = torch::randn({n, n}), b = torch::randn({n, n});
  torch::Tensor c = torch::matmul(a, b);  // warm-up
  double best = 1e30;
  for (int r = 0; r < 5; ++r) {
    const auto t = Clock::now();
    c = torch::matmul(a, b);
    best = std::min(best, secs(t));
  }
  return 2.0 * n * n * double(n) / best / 1e9;
}

// FLOPs (2 x multiply-adds) of one view at (H, W), counted from the layer shapes.
double view_gflop(const Mast3rConfig& c, int H, int W) {
  const double N = double(H / 16) * (W / 16), E = c.enc_embed_dim, D = c.dec_embed_dim, r = c.mlp_ratio;
  double mac = N * 3 * 256 * E;                                            // patch embedding
  mac += c.enc_depth * (N * E * E * (4 + 2 * r) + 2 * N * N * E);          // encoder blocks
  mac += N * E * D + c.dec_depth * (N * D * D * (8 + 2 * r) + 4 * N * N * D);  // decoder (self + cross)
  const double F = c.dpt_feature_dim, L0 = c.dpt_layer_dims[0], L1 = c.dpt_layer_dims[1], L2 = c.dpt_layer_dims[2],
               L3 = c.dpt_layer_dims[3], n4 = 16 * N, n8 = 4 * N, n16 = N, n32 = N / 4;
  mac += N * E * L0 + n4 * L0 * L0 + N * D * L1 + n8 * L1 * L1 + N * D * L2 + N * D * L3 + n32 * 9 * L3 * L3;
  mac += 9 * F * (n4 * L0 + n8 * L1 + n16 * L2 + n32 * L3);                // layer_rn
  mac += 9 * F * F * (2 * n32 + 4 * n16 + 4 * n8 + 4 * n4);                // residual conv units
  mac += F * F * (n16 + n8 + n4 + 4 * n4);                                 // out convs after each upsampling
  mac += 9 * F * (F / 2) * 4 * n4 + 9 * (F / 2) * c.dpt_last_dim * 16 * n4 + c.dpt_last_dim * 4 * 16 * n4;  // head
  const double idim = E + D;
  if (c.desc_dim) mac += N * idim * 4 * idim + N * 4 * idim * c.local_feature_channels() * 256;
  return 2 * mac / 1e9;
}

// Which OpenBLAS build libtorch calls (the OpenMP one shares libgomp's threads with libtorch's own
// kernels; the pthread one keeps a second pool on the same cores, see scripts/install-deps.sh).
const char* blas_threading() {
  using Fn = int (*)();
  const auto f = reinterpret_cast<Fn>(dlsym(RTLD_DEFAULT, "openblas_get_parallel"));
  if (!f) return "not OpenBLAS";
  switch (f()) {
    case 0: return "OpenBLAS, single-threaded build";
    case 1: return "OpenBLAS, pthread build (a second thread pool beside libgomp's: slower)";
    case 2: return "OpenBLAS, OpenMP build";
    default: return "OpenBLAS";
  }
}

// One forward pass of the official network under libtorch's profiler, written as a Chrome trace
// (chrome://tracing, Perfetto); bench/profile_ops.py sums it by operator.
void profile(const std::string& path) {
  const Mast3rNet net(preset_config("official"));
  const torch::Tensor a = torch::rand({1, 3, 384, 512}) * 2 - 1, b = torch::rand({1, 3, 384, 512}) * 2 - 1;
  torch::InferenceMode guard;
  net.forward(a, b);
  std::ofstream os(path);
  torch::autograd::profiler::RecordProfile rp(os);
  net.forward(a, b);
}

double run(const char* name, const Mast3rConfig& cfg, int H, int W, int repeats, double limit) {
  const double rss0 = peak_rss_mb();
  const Mast3rNet net(cfg);
  const torch::Tensor a = torch::rand({1, 3, H, W}) * 2 - 1, b = torch::rand({1, 3, H, W}) * 2 - 1;
  torch::InferenceMode guard;
  net.forward(a, b);  // warm-up (allocator, oneDNN kernels)
  double best = 1e30;
  ForwardTimings best_t;
  for (int r = 0; r < repeats; ++r) {
    ForwardTimings t;
    const auto t0 = Clock::now();
    net.forward(a, b, &t);
    const double s = secs(t0);
    if (s < best) best = s, best_t = t;
  }
  const double gflop = 2 * view_gflop(cfg, H, W);  // two views
  std::printf("%-9s %dx%d pair: %8.3f s   %7.1f GFLOP  %6.1f GFLOP/s (%4.0f%% of matmul)   peak RSS +%.0f MB   "
              "%.1f M params\n", name, W, H, best, gflop, gflop / best, 100 * gflop / best / limit, peak_rss_mb() - rss0,
              double(net.parameter_count()) / 1e6);
  std::printf("          stages: encoder %.3f s, decoders %.3f s, DPT heads %.3f s, local-feature heads %.3f s\n",
              best_t.encoder, best_t.decoder, best_t.dpt, best_t.local_features);
  return gflop / best;
}
// Loading the official network (2.75 GB of float32) from a warm page cache: the safetensors file
// mapped and copied once into one parameter block, against the path used before (whole tensors read,
// widened, cloned, then copied), and a PyTorch .pth of the same weights written by python3-torch.
void load(const std::string& dir) {
  namespace fs = std::filesystem;
  fs::create_directories(dir);
  const std::string st = dir + "/official_f32.safetensors", pth = dir + "/official_f32.pth";
  {
    const Mast3rNet net(preset_config("official"));
    net.save(st);
  }
  auto timed = [](const char* what, const std::function<void()>& f) {
    double best = 1e30;
    for (int r = 0; r < 2; ++r) {
      const auto t = Clock::now();
      f();
      best = std::min(best, secs(t));
    }
    std::printf("  %-52s %6.2f s  (best of 2)\n", what, best);
    return best;
  };
  std::printf("official checkpoint, %.2f GB float32, page cache warm:\n", double(fs::file_size(st)) / 1e9);
  const double now = timed("Mast3rNet::load(safetensors) (mapped, one copy)", [&] { (void)Mast3rNet::load(st); });
  const double before = timed("previous path (read, widen, clone, assign)", [&] {
    const SafetensorsTensors t = read_safetensors_tensors(st);
    Mast3rNet net(config_from_metadata(t.metadata, st));
    net.assign(t.tensors, st);
  });
  std::printf("  ratio previous / now: %.1fx\n", before / now);
  const std::string py = "/usr/bin/python3";
  const std::string make = py + " -c \"import json,struct,sys,torch; r=open(sys.argv[1],'rb'); n=struct.unpack('<Q',r.read(8))[0]; "
      "h=json.loads(r.read(n)); m=h.pop('__metadata__'); d=r.read(); "
      "import argparse; sd={k: torch.frombuffer(bytearray(d[v['data_offsets'][0]:v['data_offsets'][1]]), dtype=torch.float32).reshape(v['shape']) for k,v in h.items()}; "
      "torch.save({'model': sd, 'args': argparse.Namespace(model=m['model'])}, sys.argv[2])\" " + st + " " + pth + " 2>/dev/null";
  if (std::system(make.c_str()) == 0) {
    timed("Mast3rNet::load(.pth written by torch.save)", [&] { (void)Mast3rNet::load(pth); });
  } else {
    std::printf("  (no python3-torch: the .pth load is not measured)\n");
  }
  fs::remove_all(dir);
}
}  // namespace

int main(int argc, char** argv) {
  set_torch_threads(0);
  const bool quick = argc > 1 && std::string(argv[1]) == "--quick";
  if (argc > 1 && std::string(argv[1]) == "--load") {
    load(argc > 2 ? argv[2] : (std::filesystem::temp_directory_path() / "skyreg_bench_load").string());
    return 0;
  }
  if (argc > 2 && std::string(argv[1]) == "--profile") {
    profile(argv[2]);
    return 0;
  }
  std::printf("torch threads: %d, BLAS: %s\n", torch::get_num_threads(), blas_threading());
  double limit = matmul_gflops(2048);
  std::printf("matmul 2048^2 float32: %.1f GFLOP/s (the machine's practical limit in this run)\n", limit);
  run("tiny", preset_config("tiny"), 384, 512, 5, limit);
  run("tiny", preset_config("tiny"), 48, 64, 20, limit);
  if (!quick) {
    const double rate = run("official", preset_config("official"), 384, 512, 2, limit);
    // The machine is shared: the product is measured again after the network, and the better of the
    // two is the limit the network's share is taken of (a slow moment never flatters the share).
    const double after = matmul_gflops(2048);
    limit = std::max(limit, after);
    std::printf("matmul 2048^2 float32 again: %.1f GFLOP/s; official pair: %.0f%% of the better one\n", after,
                100 * rate / limit);
  }
  return 0;
}
