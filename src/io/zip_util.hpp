#pragma once
// What the io module's two zip readers (.npz, PyTorch checkpoints) share over libzip.
#include <zip.h>

#include <cstdint>
#include <string>

namespace skyreg::io {

// zip_open read-only, or fail(path, `what` + ": " + libzip's reason).
zip_t* open_zip_or_fail(const std::string& path, const std::string& what);
// Exactly n bytes of an open member into dst; throws skyreg::Error naming `what` otherwise.
void zip_read_exact(zip_file_t* f, uint8_t* dst, uint64_t n, const std::string& what);

}  // namespace skyreg::io
