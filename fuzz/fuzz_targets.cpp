#include "fuzz_targets.hpp"

#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/model/config.hpp"
#include "skyreg/dataset/cameras.hpp"
#include "skyreg/dataset/las.hpp"
#include "skyreg/eval/report.hpp"
#include "skyreg/io/checkpoint.hpp"
#include "skyreg/io/npy.hpp"
#include "skyreg/io/pickle.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/train/data.hpp"

namespace skyreg::fuzz {

std::string bytes_as_file(const uint8_t* data, size_t size, const char* suffix) {
  // One reusable path per process: a memfd seen through /proc (no disk), else a temp file.
  static int fd = -1;
  static std::string path;
  if (fd < 0) {
    fd = memfd_create("skyreg-fuzz", 0);
    if (fd >= 0) path = "/proc/self/fd/" + std::to_string(fd);
  }
  if (fd >= 0) {
    if (ftruncate(fd, 0) != 0 || pwrite(fd, data, size, 0) != ssize_t(size)) return "";
    return path;
  }
  const std::string p = "/tmp/skyreg-fuzz-" + std::to_string(getpid()) + suffix;
  FILE* f = std::fopen(p.c_str(), "wb");
  if (!f) return "";
  std::fwrite(data, 1, size, f);
  std::fclose(f);
  return p;
}

void npy(const uint8_t* data, size_t size) {
  try {
    const io::NdArray a = io::parse_npy(data, size);
    (void)a.to_f64();
  } catch (const Error&) {
  }
}

void npz(const uint8_t* data, size_t size) {
  const std::string p = bytes_as_file(data, size, ".npz");
  if (p.empty()) return;
  try {
    io::NpzReader z(p);
    for (const auto& k : z.keys()) {
      try {
        (void)z.read(k);
        (void)z.read_raster_f64(k);
      } catch (const Error&) {
      }
    }
    (void)io::classify_npz(z);
  } catch (const Error&) {
  }
  for (auto reader : {+[](const std::string& f) { (void)io::read_prediction_npz(f); },
                      +[](const std::string& f) { (void)io::read_ground_truth_npz(f, geo::EarthModel::sphere()); },
                      +[](const std::string& f) { (void)io::read_frame_npz(f); },
                      +[](const std::string& f) { (void)io::read_eval_npz(f); }}) {
    try {
      reader(p);
    } catch (const Error&) {
    }
  }
}

void safetensors(const uint8_t* data, size_t size) {
  const std::string p = bytes_as_file(data, size, ".safetensors");
  if (p.empty()) return;
  try {
    io::SafetensorsReader r(p);
    for (const auto& k : r.keys()) (void)r.read(k).to_f64();
  } catch (const Error&) {
  }
}

void pth(const uint8_t* data, size_t size) {
  const std::string p = bytes_as_file(data, size, ".pth");
  if (p.empty()) return;
  try {
    const io::CheckpointReader r(p);
    for (const auto& k : r.keys()) {
      try {
        (void)r.read(k).to_f64();
      } catch (const Error&) {
      }
    }
  } catch (const Error&) {
  }
}

void pickle(const uint8_t* data, size_t size) {
  try {
    const io::pickle::Document doc = io::pickle::parse(data, size);
    (void)io::pickle::repr(doc.root(), 4096);
    if (doc.root().mapping()) (void)doc.root().get("model");
  } catch (const Error&) {
  }
}

void eval_json(const uint8_t* data, size_t size) {
  const auto j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded()) return;
  try {
    const eval::EvalReport r = eval::report_from_json(j, "fuzz.json");
    (void)eval::merge_reports({r}, {"fuzz.json"});
    (void)eval::to_json(r);
  } catch (const Error&) {
  }
}

void las(const uint8_t* data, size_t size) {
  std::vector<dataset::LasPoint> points;
  dataset::LasHeader header;
  dataset::LasCrs crs;
  try {
    dataset::LasReader r(data, size, "fuzz.las");
    header = r.header();
    crs = r.crs();
    std::vector<dataset::LasPoint> chunk;
    while (r.read(chunk, 4096)) points.insert(points.end(), chunk.begin(), chunk.end());
  } catch (const Error&) {
    return;
  }
  if (!crs.horizontal.empty()) {
    try {
      const dataset::LasGeodeticConverter conv(crs, "fuzz.las");
      const std::vector<dataset::LasPoint> few(points.begin(), points.begin() + std::min<size_t>(points.size(), 16));
      (void)conv.to_geodetic(few);
    } catch (const Error&) {
    }
  }
  // The writer on whatever the reader accepted, and the reader on the writer's output.
  try {
    dataset::LasWriteOptions o;
    o.version_minor = std::clamp(int(header.version_minor), 2, 4);
    o.point_format = header.point_format;
    o.scale = header.scale;
    o.auto_offset = false;
    o.offset = header.offset;
    o.crs = crs.horizontal;
    const std::string bytes = dataset::las_bytes(points, o, "fuzz-out.las");
    (void)dataset::read_las(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size(), "fuzz-out.las");
  } catch (const Error&) {
  }
}

void mast3r_config(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const size_t nl = text.find('\n');
  try {
    const model::Mast3rConfig c =
        model::parse_mast3r_config(text.substr(0, nl), nl == std::string::npos ? "" : text.substr(nl + 1));
    // What a parsed configuration drives: the parameter layout (sizes bounded by the parser) and
    // the printed string, which must parse back to the same configuration.
    if (model::parameter_count(c) < 0) __builtin_trap();
    if (model::parse_mast3r_config(c.constructor_string()).constructor_string() != c.constructor_string())
      __builtin_trap();
  } catch (const Error&) {
  }
}

void json_files(const uint8_t* data, size_t size) {
  const auto j = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (!j.is_discarded()) {
    try {
      for (const char* split : {"train", "all", "urban"}) (void)train::pairs_from_manifest(j, "/fuzz-root", split, "fuzz.json");
    } catch (const Error&) {
    }
  }
  // The camera reader picks JSON by the name: a .json link to the in-memory file.
  struct Link {  // removed when the process exits, so fuzz runs and their ctest leave nothing in /tmp
    std::string path;
    ~Link() {
      if (path.rfind("/tmp/skyreg-fuzz-cameras-", 0) == 0) ::unlink(path.c_str());
    }
  };
  static Link owned;
  std::string& link = owned.path;
  const std::string path = bytes_as_file(data, size, ".json");
  if (path.empty()) return;
  if (link.empty()) {
    link = "/tmp/skyreg-fuzz-cameras-" + std::to_string(getpid()) + ".json";
    ::unlink(link.c_str());
    if (path.rfind("/proc/", 0) != 0 || ::symlink(path.c_str(), link.c_str()) != 0) link = path;
  }
  try {
    (void)dataset::read_camera_file(link, geo::EarthModel::sphere(), 64, 48);
  } catch (const Error&) {
  }
}

}  // namespace skyreg::fuzz
