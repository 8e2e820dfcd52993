#pragma once
// The fuzz entry points: each takes arbitrary bytes and must either succeed or throw skyreg::Error,
// never crash, leak or hit undefined behaviour. Built as libFuzzer targets with clang
// (`make fuzz`) and, with any compiler, as a replay of tests/data/fuzz-regressions in ctest.
#include <cstddef>
#include <cstdint>
#include <string>

namespace skyreg::fuzz {

void npy(const uint8_t* data, size_t size);
void npz(const uint8_t* data, size_t size);          // archive + every array + the SkyReg readers
void safetensors(const uint8_t* data, size_t size);  // header + every tensor
void pth(const uint8_t* data, size_t size);          // a PyTorch zip checkpoint: pickle, storages, every tensor
void pickle(const uint8_t* data, size_t size);       // the pickle reader alone, and its rendering
void eval_json(const uint8_t* data, size_t size);    // `skyreg eval` JSON as eval-merge reads it
void las(const uint8_t* data, size_t size);          // LAS header, (E)VLRs + CRS, every point, a rewrite
void mast3r_config(const uint8_t* data, size_t size);  // constructor string [\n overrides] + the layout
void json_files(const uint8_t* data, size_t size);  // manifest.json (bench/train pairs) and build's camera JSON

// The bytes as a file (in memory where the system allows), for readers that take paths.
std::string bytes_as_file(const uint8_t* data, size_t size, const char* suffix);

}  // namespace skyreg::fuzz
