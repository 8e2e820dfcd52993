// libFuzzer target: skyreg::fuzz::pickle (see fuzz_targets.hpp).
#include "fuzz_targets.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  skyreg::fuzz::pickle(data, size);
  return 0;
}
