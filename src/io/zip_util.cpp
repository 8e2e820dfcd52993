#include "zip_util.hpp"

#include "skyreg/core/error.hpp"

namespace skyreg::io {

zip_t* open_zip_or_fail(const std::string& path, const std::string& what) {
  int err = 0;
  zip_t* z = zip_open(path.c_str(), ZIP_RDONLY, &err);
  if (!z) {
    zip_error_t ze;
    zip_error_init_with_code(&ze, err);
    const std::string msg = zip_error_strerror(&ze);
    zip_error_fini(&ze);
    fail(path, what + ": " + msg);
  }
  return z;
}

void zip_read_exact(zip_file_t* f, uint8_t* dst, uint64_t n, const std::string& what) {
  uint64_t got = 0;
  while (got < n) {
    const zip_int64_t r = zip_fread(f, dst + got, n - got);
    if (r < 0) throw Error(what + ": " + zip_file_strerror(f));
    if (r == 0) throw Error(what + ": member is truncated");
    got += uint64_t(r);
  }
}

}  // namespace skyreg::io
