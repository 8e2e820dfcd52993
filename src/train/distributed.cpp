// c10d process group (Gloo) for data-parallel training.
#define USE_C10D_GLOO 1
#include "distributed.hpp"

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <cstdlib>
#include <string>

#include "skyreg/core/error.hpp"

namespace skyreg::train {

struct DataParallel::Impl {
  c10::intrusive_ptr<c10d::ProcessGroupGloo> group;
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
  auto impl = std::make_unique<Impl>();
  try {
    c10d::TCPStoreOptions so;
    so.port = uint16_t(port);
    so.isServer = rank == 0;
    so.numWorkers = size_t(world);
    so.timeout = std::chrono::seconds(120);
    auto store = c10::make_intrusive<c10d::TCPStore>(host, so);
    auto opts = c10d::ProcessGroupGloo::Options::create();
    opts->timeout = std::chrono::seconds(600);
    opts->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    impl->group = c10::make_intrusive<c10d::ProcessGroupGloo>(store, rank, world, opts);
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
  for (const auto& t : tensors) flat_in.push_back(t.detach().reshape({-1}).to(torch::kCPU));
  std::vector<torch::Tensor> buf{torch::cat(flat_in)};
  impl_->group->allreduce(buf)->wait();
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
    std::vector<torch::Tensor> buf{t.detach().to(torch::kCPU).contiguous()};
    impl_->group->broadcast(buf)->wait();
    t.copy_(buf[0]);
  }
}

void DataParallel::barrier() { impl_->group->barrier()->wait(); }

}  // namespace skyreg::train
