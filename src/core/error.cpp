#include "skyreg/core/error.hpp"

namespace skyreg {

void fail(const std::string& path, const std::string& problem) {
  throw Error(path.empty() ? problem : path + ": " + problem);
}

void fail(const std::string& problem) { throw Error(problem); }

}  // namespace skyreg
