#pragma once
// Helpers shared by the test suites.
#include <unistd.h>

#include <filesystem>
#include <functional>
#include <string>

#include "skyreg/core/error.hpp"

namespace skyreg::test {

// A per-process scratch folder under the system temp dir: temp_path("suite", "x.npz").
inline std::string temp_path(const std::string& suite, const std::string& name) {
  const std::filesystem::path d =
      std::filesystem::temp_directory_path() / ("skyreg_test_" + suite + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  return (d / name).string();
}

// The message of the skyreg::Error that f throws, or "" when it throws none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const skyreg::Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace skyreg::test
