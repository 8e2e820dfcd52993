// Replays every file under tests/data/fuzz-regressions/<target>/ through its fuzz entry point, so the
// inputs that once crashed a parser are checked on every build, with any compiler.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <vector>

#include "fuzz_targets.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: fuzz_replay DIR\n");
    return 2;
  }
  const std::map<std::string, void (*)(const uint8_t*, size_t)> targets{
      {"npy", skyreg::fuzz::npy}, {"npz", skyreg::fuzz::npz}, {"safetensors", skyreg::fuzz::safetensors},
      {"pth", skyreg::fuzz::pth}, {"pickle", skyreg::fuzz::pickle},
      {"eval_json", skyreg::fuzz::eval_json}, {"las", skyreg::fuzz::las},
      {"mast3r_config", skyreg::fuzz::mast3r_config}, {"json_files", skyreg::fuzz::json_files}};
  size_t files = 0;
  for (const auto& [name, fn] : targets) {
    const std::filesystem::path dir = std::filesystem::path(argv[1]) / name;
    if (!std::filesystem::is_directory(dir)) continue;
    for (const auto& e : std::filesystem::directory_iterator(dir)) {
      std::ifstream in(e.path(), std::ios::binary);
      const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
      fn(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
      ++files;
    }
  }
  std::printf("replayed %zu inputs, none crashed\n", files);
  return files ? 0 : 1;
}
