#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <filesystem>
#include <cstring>
#include <fstream>

#include "checkpoint_impl.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/memory.hpp"
#include "skyreg/io/safetensors.hpp"

namespace skyreg::io {

size_t CheckpointTensor::bytes() const { return checked_numel(shape, dtype_size(dtype)) * dtype_size(dtype); }

namespace {

// A safetensors file seen through one read-only mapping: a tensor is copied once, from the page
// cache to its destination (a 2.75 GB checkpoint streams at memory speed when the file is cached).
class MappedSafetensors : public CheckpointReader::Impl {
 public:
  explicit MappedSafetensors(const std::string& p) : reader_(p) {
    path = p;
    keys = reader_.keys();
    for (const std::string& k : keys) tensors[k] = {reader_.info(k).dtype, reader_.info(k).shape};
    metadata = reader_.metadata();
    std::ifstream in(p, std::ios::binary | std::ios::ate);
    size_ = size_t(in.tellg());
    if (size_ == 0) return;
    const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) fail(p, "cannot open for reading");
    void* m = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
    ::close(fd);
    if (m == MAP_FAILED) fail(p, std::string("cannot map the file: ") + std::strerror(errno));
    ::madvise(m, size_, MADV_SEQUENTIAL);
    map_ = static_cast<const uint8_t*>(m);
  }
  ~MappedSafetensors() override {
    if (map_) ::munmap(const_cast<uint8_t*>(map_), size_);
  }
  const char* format() const override { return "safetensors"; }
  void read_into(const std::string& key, void* dst) const override {
    const TensorInfo& t = reader_.info(key);
    const uint64_t begin = reader_.data_offset() + t.begin, n = t.end - t.begin;
    if (!map_ || begin + n > size_) fail(path, "tensor '" + key + "' is truncated");  // the file shrank
    std::memcpy(dst, map_ + begin, size_t(n));
  }

 private:
  SafetensorsReader reader_;
  const uint8_t* map_ = nullptr;
  size_t size_ = 0;
};

bool starts_with_bytes(const std::string& path, const char* magic, size_t n) {
  std::ifstream in(path, std::ios::binary);
  std::string head(n, '\0');
  return in.read(head.data(), std::streamsize(n)) && std::memcmp(head.data(), magic, n) == 0;
}

}  // namespace

bool looks_like_zip(const std::string& path) {
  return starts_with_bytes(path, "PK\x03\x04", 4) || starts_with_bytes(path, "PK\x05\x06", 4);
}

CheckpointReader::CheckpointReader(const std::string& path) {
  if (!path_exists(path)) fail(path, "no such file");
  if (path_is_directory(path)) fail(path, "is a folder, not a checkpoint file");
  std::error_code ec;
  if (std::filesystem::file_size(path, ec) == 0 && !ec) fail(path, "is empty (0 bytes): an interrupted download?");
  if (looks_like_zip(path)) {
    impl_ = open_torch_checkpoint(path);
  } else if (starts_with_bytes(path, "\x80\x02\x8a\x0a\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19", 14)) {
    fail(path, "a PyTorch checkpoint in the legacy format (before PyTorch 1.6); load it and torch.save it again "
               "with PyTorch >= 1.6, or convert it with tools/convert_checkpoint.py");
  } else {
    impl_ = std::make_unique<MappedSafetensors>(path);
  }
}

CheckpointReader::~CheckpointReader() = default;
CheckpointReader::CheckpointReader(CheckpointReader&&) noexcept = default;
CheckpointReader& CheckpointReader::operator=(CheckpointReader&&) noexcept = default;

const std::string& CheckpointReader::path() const { return impl_->path; }
const char* CheckpointReader::format() const { return impl_->format(); }
const std::vector<std::string>& CheckpointReader::keys() const { return impl_->keys; }
bool CheckpointReader::has(const std::string& key) const { return impl_->tensors.count(key) != 0; }
const std::map<std::string, std::string>& CheckpointReader::metadata() const { return impl_->metadata; }

const CheckpointTensor& CheckpointReader::info(const std::string& key) const {
  const auto it = impl_->tensors.find(key);
  if (it == impl_->tensors.end()) fail(impl_->path, "missing tensor '" + key + "'");
  return it->second;
}

std::map<std::string, std::vector<int64_t>> CheckpointReader::shapes() const {
  std::map<std::string, std::vector<int64_t>> s;
  for (const auto& [k, t] : impl_->tensors) s[k] = t.shape;
  return s;
}

void CheckpointReader::read_into(const std::string& key, void* dst) const {
  (void)info(key);
  impl_->read_into(key, dst);
}

NdArray CheckpointReader::read(const std::string& key) const {
  const CheckpointTensor& t = info(key);
  check_allocation(t.bytes(), impl_->path + ": tensor '" + key + "'");
  NdArray a;
  a.dtype = t.dtype;
  a.shape = t.shape;
  a.bytes.resize(t.bytes());
  impl_->read_into(key, a.bytes.data());
  return a;
}

}  // namespace skyreg::io
