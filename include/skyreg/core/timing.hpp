#pragma once
// Wall-clock seconds for the per-stage timings the commands report.
#include <chrono>

namespace skyreg {

inline double seconds_since(std::chrono::steady_clock::time_point t) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
}

}  // namespace skyreg
