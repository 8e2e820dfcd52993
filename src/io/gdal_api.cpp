#include "gdal_api.hpp"

#include <dlfcn.h>

#include <mutex>
#include <string>

#include "skyreg/core/error.hpp"

namespace skyreg::io::detail {

const GdalApi& gdal() {
  static GdalApi api;
  static std::string load_error;
  static std::once_flag once;
  std::call_once(once, [] {
    void* lib = nullptr;
    for (const char* name : {SKYREG_GDAL_LIBRARY, "libgdal.so", "libgdal.so.32"})
      if ((lib = dlopen(name, RTLD_NOW | RTLD_LOCAL))) break;
    if (!lib) {
      const char* e = dlerror();
      load_error = std::string("cannot load GDAL (") + (e ? e : "unknown error") + "): install libgdal";
      return;
    }
#define SKYREG_GDAL_LOAD(name)                                                     \
  api.name = reinterpret_cast<decltype(api.name)>(dlsym(lib, #name));             \
  if (!api.name) { load_error = "GDAL lacks the function " #name; return; }
    SKYREG_GDAL_FUNCTIONS(SKYREG_GDAL_LOAD)
#undef SKYREG_GDAL_LOAD
    api.GDALAllRegister();
    api.CPLSetErrorHandler(api.CPLQuietErrorHandler);
    // A truncated or corrupt JPEG (a half-copied photo) is an error, not a warning under grey rows.
    api.CPLSetConfigOption("GDAL_ERROR_ON_LIBJPEG_WARNING", "TRUE");
  });
  if (!load_error.empty()) fail(load_error);
  return api;
}

std::string gdal_error(const GdalApi& g) {
  const char* m = g.CPLGetLastErrorMsg();
  return (m && *m) ? m : "unknown GDAL error";
}

}  // namespace skyreg::io::detail
