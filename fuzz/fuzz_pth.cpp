// libFuzzer target: skyreg::fuzz::pth (see fuzz_targets.hpp).
#include "fuzz_targets.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  skyreg::fuzz::pth(data, size);
  return 0;
}
