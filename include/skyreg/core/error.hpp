#pragma once
// One exception type for every user-facing failure. Its message is a single line that names
// the file (when there is one) and the problem, so the CLI can print it as it is.
#include <stdexcept>
#include <string>

namespace skyreg {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

// "path: problem" — the one format every file-related error uses.
[[noreturn]] void fail(const std::string& path, const std::string& problem);
[[noreturn]] void fail(const std::string& problem);

}  // namespace skyreg
