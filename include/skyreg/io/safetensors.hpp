#pragma once
// safetensors files (8-byte little-endian header length, JSON header, raw little-endian data).
// The reader validates every offset against the file size before reading any tensor.
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "skyreg/io/ndarray.hpp"

namespace skyreg::io {

struct TensorInfo {
  DType dtype = DType::F32;
  std::vector<int64_t> shape;
  uint64_t begin = 0, end = 0;  // byte offsets within the data section
};

class SafetensorsReader {
 public:
  explicit SafetensorsReader(const std::string& path);
  const std::string& path() const { return path_; }
  // Tensor names in file order (the header's order).
  const std::vector<std::string>& keys() const { return keys_; }
  bool has(const std::string& key) const { return tensors_.count(key) != 0; }
  const TensorInfo& info(const std::string& key) const;
  const std::map<std::string, std::string>& metadata() const { return metadata_; }
  NdArray read(const std::string& key) const;
  uint64_t data_offset() const { return data_offset_; }  // where the data section starts in the file

 private:
  std::string path_;
  uint64_t data_offset_ = 0;
  std::vector<std::string> keys_;
  std::map<std::string, TensorInfo> tensors_;
  std::map<std::string, std::string> metadata_;
};

std::string safetensors_dtype_name(DType t);  // "F32", "BF16", ...

// Writes tensors in the given order (atomically), with optional string metadata.
void write_safetensors(const std::string& path, const std::vector<std::pair<std::string, NdArray>>& tensors,
                       const std::map<std::string, std::string>& metadata = {});

// The same, streamed: tensor i (dtype and shape from `specs`) is filled by fill(i, buffer) into a
// buffer of its size just before it is written, so a checkpoint of many GB needs one tensor of memory.
struct TensorSpec {
  std::string name;
  DType dtype = DType::F32;
  std::vector<int64_t> shape;
};
void write_safetensors_streamed(const std::string& path, const std::vector<TensorSpec>& specs,
                                const std::map<std::string, std::string>& metadata,
                                const std::function<void(size_t, uint8_t*)>& fill);

}  // namespace skyreg::io
