// The reduced build of scripts/gpu-check.sh has no libzip: PyTorch .pth checkpoints are refused with
// a pointer to the conversion, and safetensors files load as everywhere else.
#include "../src/io/checkpoint_impl.hpp"
#include "skyreg/core/error.hpp"

namespace skyreg::io {

std::unique_ptr<CheckpointReader::Impl> open_torch_checkpoint(const std::string& path) {
  fail(path, "this reduced build (gpu_check) reads safetensors only: run `skyreg model convert " + path +
                 " OUT.safetensors` on a full build first");
}

}  // namespace skyreg::io
