#pragma once
// A checkpoint's tensors by name, whatever the file: a safetensors file (memory-mapped) or a PyTorch
// checkpoint as torch.save writes it since PyTorch 1.6 (a zip of `<name>/data.pkl`,
// `<name>/data/<key>` storages and `<name>/byteorder`), read without Python. Torch-free.
//
// For a .pth: the state dict is the pickle's `model` (or `state_dict`) entry, else the pickle itself
// when it maps names to tensors; metadata `model` is the constructor string in `args.model`
// (`args` an argparse.Namespace or a dict), as the released MASt3R / DUSt3R checkpoints carry it.
// Entries that are not tensors are left out, and nothing in the pickle is executed.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "skyreg/io/ndarray.hpp"

namespace skyreg::io {

struct CheckpointTensor {
  DType dtype = DType::F32;     // as stored
  std::vector<int64_t> shape;
  size_t bytes() const;
};

class CheckpointReader {
 public:
  explicit CheckpointReader(const std::string& path);
  ~CheckpointReader();
  CheckpointReader(CheckpointReader&&) noexcept;
  CheckpointReader& operator=(CheckpointReader&&) noexcept;

  const std::string& path() const;
  const char* format() const;  // "safetensors" or "pytorch"
  const std::vector<std::string>& keys() const;  // in file order
  bool has(const std::string& key) const;
  const CheckpointTensor& info(const std::string& key) const;
  std::map<std::string, std::vector<int64_t>> shapes() const;  // every tensor's shape, by name
  // safetensors: its __metadata__. pytorch: `model` (args.model) when present, `format` = "pytorch",
  // `epoch` when the pickle has an integer one.
  const std::map<std::string, std::string>& metadata() const;
  // The elements in C order, little-endian, as stored (info(key).dtype), into dst of info(key).bytes().
  void read_into(const std::string& key, void* dst) const;
  NdArray read(const std::string& key) const;

  class Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// True when the file starts like a zip archive (a PyTorch checkpoint, an .npz, ...).
bool looks_like_zip(const std::string& path);

}  // namespace skyreg::io
