#include "skyreg/io/npz.hpp"

#include <zip.h>

#include <algorithm>
#include <filesystem>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

namespace {
zip_t* Z(void* p) { return static_cast<zip_t*>(p); }

// Deflate cannot expand data by more than about 1032:1, so a member claiming more than this is a zip
// bomb or a corrupt directory: refuse it before allocating anything.
constexpr uint64_t kMaxDeflateRatio = 1100;

struct ZipFile {
  zip_file_t* f;
  ~ZipFile() { if (f) zip_fclose(f); }
};

void read_exact(zip_file_t* f, uint8_t* dst, size_t n, const std::string& what) {
  size_t got = 0;
  while (got < n) {
    const zip_int64_t r = zip_fread(f, dst + got, n - got);
    if (r < 0) throw Error(what + ": " + zip_file_strerror(f));
    if (r == 0) throw Error(what + ": member is truncated");
    got += size_t(r);
  }
}
}  // namespace

NpzReader::NpzReader(const std::string& path) : path_(path) {
  if (!path_exists(path)) fail(path, "no such file");
  if (path_is_directory(path)) fail(path, "is a folder, not an .npz file");
  int err = 0;
  zip_ = zip_open(path.c_str(), ZIP_RDONLY, &err);
  if (!zip_) {
    zip_error_t ze;
    zip_error_init_with_code(&ze, err);
    const std::string msg = zip_error_strerror(&ze);
    zip_error_fini(&ze);
    fail(path, "not a valid .npz (zip) file: " + msg);
  }
  const zip_int64_t n = zip_get_num_entries(Z(zip_), 0);
  for (zip_int64_t i = 0; i < n; ++i) {
    const char* name = zip_get_name(Z(zip_), zip_uint64_t(i), 0);
    if (!name) continue;
    std::string key(name);
    if (key.size() > 4 && key.compare(key.size() - 4, 4, ".npy") == 0) key.resize(key.size() - 4);
    if (index_.emplace(key, i).second) keys_.push_back(key);
  }
}

NpzReader::~NpzReader() {
  if (zip_) zip_discard(Z(zip_));
}

bool NpzReader::has(const std::string& key) const { return index_.count(key) != 0; }

int64_t NpzReader::member_index(const std::string& key) const {
  auto it = index_.find(key);
  if (it == index_.end()) fail(path_, "missing array '" + key + "'");
  return it->second;
}

size_t NpzReader::member_size(const std::string& key) const {
  zip_stat_t st;
  if (zip_stat_index(Z(zip_), zip_uint64_t(member_index(key)), 0, &st) != 0) fail(path_, "cannot stat '" + key + "'");
  return size_t(st.size);
}

NpyHeader NpzReader::header(const std::string& key) const {
  const int64_t idx = member_index(key);
  zip_stat_t st;
  if (zip_stat_index(Z(zip_), zip_uint64_t(idx), 0, &st) != 0) fail(path_, "cannot stat '" + key + "'");
  ZipFile f{zip_fopen_index(Z(zip_), zip_uint64_t(idx), 0)};
  if (!f.f) fail(path_, "cannot open member '" + key + "': " + zip_strerror(Z(zip_)));
  try {
    std::vector<uint8_t> head(std::min<uint64_t>(st.size, 12));
    read_exact(f.f, head.data(), head.size(), key);
    if (head.size() < 10) throw Error("not a .npy array (member too short)");
    const size_t len = head[6] == 1 ? (size_t(head[8]) | size_t(head[9]) << 8) + 10
                                    : (size_t(head[8]) | size_t(head[9]) << 8 | size_t(head[10]) << 16 |
                                       size_t(head[11]) << 24) + 12;
    if (len > st.size || len > (1u << 20) + 12) throw Error("truncated .npy header");
    const size_t have = head.size();
    head.resize(len);
    read_exact(f.f, head.data() + have, len - have, key);
    return parse_npy_header(head.data(), head.size());
  } catch (const Error& e) {
    fail(path_, "array '" + key + "': " + e.what());
  }
}

NdArray NpzReader::read(const std::string& key) const {
  const int64_t idx = member_index(key);
  zip_stat_t st;
  if (zip_stat_index(Z(zip_), zip_uint64_t(idx), 0, &st) != 0) fail(path_, "cannot stat '" + key + "'");
  if ((st.valid & ZIP_STAT_COMP_SIZE) && (st.valid & ZIP_STAT_SIZE) &&
      st.size > kMaxDeflateRatio * st.comp_size + 4096)
    fail(path_, "array '" + key + "' claims " + std::to_string(st.size) + " bytes from " +
                    std::to_string(st.comp_size) + " compressed: refused as a zip bomb");
  const NpyHeader h = header(key);
  const size_t need = h.data_bytes();
  if (h.header_bytes + need > st.size)
    fail(path_, "array '" + key + "': truncated .npy data (header claims " + std::to_string(need) + " bytes, member holds " +
                    std::to_string(st.size - std::min<uint64_t>(st.size, h.header_bytes)) + ")");
  ZipFile f{zip_fopen_index(Z(zip_), zip_uint64_t(idx), 0)};
  if (!f.f) fail(path_, "cannot open member '" + key + "': " + zip_strerror(Z(zip_)));
  try {
    std::vector<uint8_t> skip(h.header_bytes);
    read_exact(f.f, skip.data(), skip.size(), key);
    std::vector<uint8_t> data(need);
    read_exact(f.f, data.data(), need, key);
    // Drain to the end so libzip verifies the member's CRC (corrupt data is refused, not returned).
    uint8_t tail[4096];
    for (zip_int64_t r; (r = zip_fread(f.f, tail, sizeof tail)) != 0;)
      if (r < 0) throw Error(zip_file_strerror(f.f));
    return npy_array_from_data(h, std::move(data));
  } catch (const Error& e) {
    fail(path_, "array '" + key + "': " + e.what());
  }
}

Raster<double> NpzReader::read_raster_f64(const std::string& key) const {
  const NpyHeader h = header(key);
  if (h.shape.size() != 2 || h.fortran_order || h.big_endian || h.shape[0] > (1 << 30) || h.shape[1] > (1 << 30))
    return to_raster_f64(read(key), key);  // rare layouts: take the general path
  const int64_t idx = member_index(key);
  zip_stat_t st;
  if (zip_stat_index(Z(zip_), zip_uint64_t(idx), 0, &st) != 0) fail(path_, "cannot stat '" + key + "'");
  if ((st.valid & ZIP_STAT_COMP_SIZE) && st.size > kMaxDeflateRatio * st.comp_size + 4096)
    fail(path_, "array '" + key + "' claims " + std::to_string(st.size) + " bytes from " +
                    std::to_string(st.comp_size) + " compressed: refused as a zip bomb");
  const size_t need = h.data_bytes();
  if (h.header_bytes + need > st.size) fail(path_, "array '" + key + "': truncated .npy data");
  Raster<double> r;
  r.rows = int(h.shape[0]);
  r.cols = int(h.shape[1]);
  r.data.resize(size_t(r.rows) * r.cols);
  ZipFile f{zip_fopen_index(Z(zip_), zip_uint64_t(idx), 0)};
  if (!f.f) fail(path_, "cannot open member '" + key + "': " + zip_strerror(Z(zip_)));
  try {
    std::vector<uint8_t> skip(h.header_bytes);
    read_exact(f.f, skip.data(), skip.size(), key);
    if (h.dtype == DType::F64) {
      read_exact(f.f, reinterpret_cast<uint8_t*>(r.data.data()), need, key);
    } else {
      const size_t item = dtype_size(h.dtype), per_chunk = 1 << 16;
      NdArray chunk;
      chunk.dtype = h.dtype;
      for (size_t done = 0; done < r.data.size();) {
        const size_t k = std::min(per_chunk, r.data.size() - done);
        chunk.shape = {int64_t(k)};
        chunk.bytes.resize(k * item);
        read_exact(f.f, chunk.bytes.data(), k * item, key);
        if (h.dtype == DType::F32) {
          const float* src = reinterpret_cast<const float*>(chunk.bytes.data());
          for (size_t i = 0; i < k; ++i) r.data[done + i] = src[i];
        } else {
          for (size_t i = 0; i < k; ++i) r.data[done + i] = chunk.at_f64(i);
        }
        done += k;
      }
    }
    uint8_t tail[4096];
    for (zip_int64_t n; (n = zip_fread(f.f, tail, sizeof tail)) != 0;)
      if (n < 0) throw Error(zip_file_strerror(f.f));
  } catch (const Error& e) {
    fail(path_, "array '" + key + "': " + e.what());
  }
  return r;
}

std::map<std::string, NdArray> read_npz(const std::string& path) {
  NpzReader r(path);
  std::map<std::string, NdArray> out;
  for (const auto& k : r.keys()) out.emplace(k, r.read(k));
  return out;
}

NpzWriter::NpzWriter(std::string path, bool compress) : path_(std::move(path)), compress_(compress) {}

void NpzWriter::add(const std::string& key, NdArray array, bool fortran_order) {
  members_.emplace_back(key + ".npy", serialize_npy(array, fortran_order));
}

void NpzWriter::close() {
  // libzip deletes an archive without members on close; an empty .npz is never what a caller meant.
  if (members_.empty()) fail(path_, "refusing to write an .npz without arrays");
  write_atomically(path_, [&](const std::string& tmp) {
    int err = 0;
    zip_t* z = zip_open(tmp.c_str(), ZIP_CREATE | ZIP_TRUNCATE, &err);
    if (!z) fail(path_, "cannot create archive");
    for (const auto& [name, bytes] : members_) {
      zip_source_t* src = zip_source_buffer(z, bytes.data(), bytes.size(), 0);
      const zip_int64_t i = src ? zip_file_add(z, name.c_str(), src, ZIP_FL_OVERWRITE | ZIP_FL_ENC_UTF_8) : -1;
      if (i < 0) {
        if (src) zip_source_free(src);
        const std::string msg = zip_strerror(z);
        zip_discard(z);
        fail(path_, "cannot add '" + name + "': " + msg);
      }
      zip_set_file_compression(z, zip_uint64_t(i), compress_ ? ZIP_CM_DEFLATE : ZIP_CM_STORE, compress_ ? 6 : 0);
    }
    if (zip_close(z) != 0) {
      const std::string msg = zip_strerror(z);
      zip_discard(z);
      fail(path_, "cannot write archive: " + msg);
    }
  });
  members_.clear();
}

}  // namespace skyreg::io
