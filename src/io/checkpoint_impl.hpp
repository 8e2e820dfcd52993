#pragma once
// The two kinds of checkpoint behind io::CheckpointReader (internal to the io module).
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "skyreg/io/checkpoint.hpp"

namespace skyreg::io {

class CheckpointReader::Impl {
 public:
  virtual ~Impl() = default;
  virtual const char* format() const = 0;
  virtual void read_into(const std::string& key, void* dst) const = 0;

  std::string path;
  std::vector<std::string> keys;
  std::map<std::string, CheckpointTensor> tensors;
  std::map<std::string, std::string> metadata;
};

std::unique_ptr<CheckpointReader::Impl> open_torch_checkpoint(const std::string& path);

}  // namespace skyreg::io
