#include "skyreg/io/json.hpp"

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

nlohmann::json read_json(const std::string& path) {
  const std::string text = read_text_file(path);
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {  // syntax errors, and numbers out of range (1E444)
    fail(path, std::string("not valid JSON: ") + e.what());
  }
}

void write_json(const std::string& path, const nlohmann::json& j) {
  // nlohmann already writes non-finite floats as null.
  // Invalid UTF-8 (a file name in Latin-1, say) is written as U+FFFD rather than failing the whole write.
  write_text_atomically(path, j.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n");
}

}  // namespace skyreg::io
