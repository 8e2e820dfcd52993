// libFuzzer target: skyreg::fuzz::mast3r_config (see fuzz_targets.hpp).
#include "fuzz_targets.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  skyreg::fuzz::mast3r_config(data, size);
  return 0;
}
