// libFuzzer target: skyreg::fuzz::eval_json (see fuzz_targets.hpp).
#include "fuzz_targets.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  skyreg::fuzz::eval_json(data, size);
  return 0;
}
