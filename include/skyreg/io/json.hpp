#pragma once
// JSON reports and manifests (nlohmann::json), read and written with errors that name the file.
#include <string>

#include <nlohmann/json.hpp>

namespace skyreg::io {

nlohmann::json read_json(const std::string& path);
// Pretty-printed (2 spaces), atomically. NaN/inf numbers become null, which every JSON reader accepts.
void write_json(const std::string& path, const nlohmann::json& j);

}  // namespace skyreg::io
