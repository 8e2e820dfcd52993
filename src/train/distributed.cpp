// c10d process group for data-parallel training: Gloo (CPU buffers; Debian's libtorch), or NCCL
// (GPU buffers) in a build against a CUDA libtorch that defines USE_C10D_NCCL (scripts/gpu-check.sh).
#define USE_C10D_GLOO 1
#include "distributed.hpp"

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#ifdef USE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include <cstdio>
#include <cstdlib>
#include <string>

#include "skyreg/core/error.hpp"

namespace skyreg::train {

struct DataParallel::Impl {
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
#ifdef USE_C10D_NCCL
  c10::intrusive_ptr<c10d::ProcessGroupNCCL> nccl;
#endif
  bool on_gpu() const {
#ifdef USE_C10D_NCCL
    return bool(nccl);
#else
    return false;
#endif
  }
  void allreduce(std::vector<torch::Tensor>& t) {
#ifdef USE_C10D_NCCL
    if (nccl) return void(nccl->allreduce(t)->wait());
#endif
    gloo->allreduce(t)->wait();
  }
  void broadcast(std::vector<torch::Tensor>& t) {
#ifdef USE_C10D_NCCL
    if (nccl) return void(nccl->broadcast(t)->wait());
#endif
    gloo->broadcast(t)->wait();
  }
  void barrier() {
#ifdef USE_C10D_NCCL
    if (nccl) return void(nccl->barrier()->wait());
#endif
    gloo->barrier()->wait();
  }
};

namespace {
int env_int(const char* name, int fallback) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  try {
    size_t used = 0;
    const int x = std::stoi(v, &used);
    if (used != std::string(v).size()) throw std::invalid_argument(v);
    return x;
  } catch (const std::logic_error&) {
    fail(std::string("environment variable ") + name + "='" + v + "' is not an integer");
  }
}
}  // namespace

std::vector<torch::Tensor> gradients_of(const std::vector<torch::Tensor>& params) {
  std::vector<torch::Tensor> grads;
  for (const torch::Tensor& p : params) {
    if (!p.grad().defined()) p.mutable_grad() = torch::zeros_like(p);
    grads.push_back(p.grad());
  }
  return grads;
}

DataParallel::DataParallel(int rank, int world, std::unique_ptr<Impl> impl)
    : rank_(rank), world_(world), impl_(std::move(impl)) {}
DataParallel::~DataParallel() = default;

std::unique_ptr<DataParallel> DataParallel::from_environment() {
  const int world = env_int("WORLD_SIZE", 1);
  if (world <= 1) return nullptr;
  const int rank = env_int("RANK", -1);
  if (rank < 0 || rank >= world)
    fail("RANK must be set to 0.." + std::to_string(world - 1) + " when WORLD_SIZE=" + std::to_string(world));
  const char* addr = std::getenv("MASTER_ADDR");
  const std::string host = addr && *addr ? addr : "127.0.0.1";
  const int port = env_int("MASTER_PORT", 29500);
  if (port <= 0 || port > 65535) fail("MASTER_PORT must be a TCP port");
  const char* be = std::getenv("SKYREG_DIST_BACKEND");
  const std::string backend = be && *be ? be : "gloo";
  if (backend != "gloo" && backend != "nccl") fail("SKYREG_DIST_BACKEND must be gloo or nccl, not '" + backend + "'");
#ifndef USE_C10D_NCCL
  if (backend == "nccl") fail("SKYREG_DIST_BACKEND=nccl: this build's libtorch has no NCCL (Debian's has none; use gloo)");
#endif
  auto impl = std::make_unique<Impl>();
  // The rendezvous waits for every process (up to 120 s): say so, or a missing peer looks like a hang.
  std::fprintf(stderr, "train: rank %d of %d: meeting the other process%s at %s:%d (%s)\n", rank, world,
               world > 2 ? "es" : "", host.c_str(), port, backend.c_str());
  try {
    c10d::TCPStoreOptions so;
    so.port = uint16_t(port);
    so.isServer = rank == 0;
    so.numWorkers = size_t(world);
    so.timeout = std::chrono::seconds(120);
    auto store = c10::make_intrusive<c10d::TCPStore>(host, so);
#ifdef USE_C10D_NCCL
    if (backend == "nccl") {
      impl->nccl = c10::make_intrusive<c10d::ProcessGroupNCCL>(store, rank, world);
    } else
#endif
    {
      auto opts = c10d::ProcessGroupGloo::Options::create();
      opts->timeout = std::chrono::seconds(600);
      opts->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
      impl->gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(store, rank, world, opts);
    }
  } catch (const std::exception& e) {
    const std::string what = e.what();
    fail("data-parallel rendezvous at " + host + ":" + std::to_string(port) + " failed (rank " + std::to_string(rank) +
         " of " + std::to_string(world) + "): " + what.substr(0, what.find('\n')));
  }
  return std::unique_ptr<DataParallel>(new DataParallel(rank, world, std::move(impl)));
}

void DataParallel::average(const std::vector<torch::Tensor>& tensors) {
  if (tensors.empty()) return;
  std::vector<torch::Tensor> flat_in;
  const torch::Device where = impl_->on_gpu() ? tensors.front().device() : torch::Device(torch::kCPU);
  for (const auto& t : tensors) flat_in.push_back(t.detach().reshape({-1}).to(where));
  std::vector<torch::Tensor> buf{torch::cat(flat_in)};
  impl_->allreduce(buf);
  buf[0].div_(double(world_));
  int64_t offset = 0;
  torch::NoGradGuard no_grad;
  for (const auto& t : tensors) {
    const int64_t n = t.numel();
    t.copy_(buf[0].narrow(0, offset, n).view(t.sizes()));
    offset += n;
  }
}

void DataParallel::broadcast(const std::vector<torch::Tensor>& tensors) {
  torch::NoGradGuard no_grad;
  for (const auto& t : tensors) {
    const torch::Device where = impl_->on_gpu() ? t.device() : torch::Device(torch::kCPU);
    std::vector<torch::Tensor> buf{t.detach().to(where).contiguous()};
    impl_->broadcast(buf);
    t.copy_(buf[0]);
  }
}

void DataParallel::barrier() { impl_->barrier(); }

}  // namespace skyreg::train
