// libFuzzer target: skyreg::fuzz::json_files (see fuzz_targets.hpp).
#include "fuzz_targets.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  skyreg::fuzz::json_files(data, size);
  return 0;
}
