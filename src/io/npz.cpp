#include "skyreg/io/npz.hpp"

#include <libdeflate.h>
#include <zip.h>

#include <algorithm>
#include <atomic>
#include <mutex>
#include <system_error>
#include <thread>
#include <cstring>
#include <memory>
#include <filesystem>

#include "skyreg/core/error.hpp"
#include "skyreg/core/memory.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/io/geotiff.hpp"
#include "zip_util.hpp"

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

}  // namespace

NpzReader::NpzReader(const std::string& path) : path_(path) {
  if (!path_exists(path)) fail(path, "no such file");
  if (path_is_directory(path)) fail(path, "is a folder, not an .npz file");
  std::error_code ec;
  file_size_ = std::filesystem::file_size(path, ec);
  if (ec) fail(path, "cannot read: " + ec.message());
  if (is_tiff_file(path))
    fail(path, "is a TIFF, not an .npz file (`eval` reads GeoTIFF predictions such as latlon.tif, not ground truth: "
               "that is an .npz)");
  zip_ = open_zip_or_fail(path, "not a valid .npz (zip) file");
  const zip_int64_t n = zip_get_num_entries(Z(zip_), 0);
  for (zip_int64_t i = 0; i < n; ++i) {
    const char* name = zip_get_name(Z(zip_), zip_uint64_t(i), 0);
    if (!name) continue;
    std::string key(name);
    if (key.size() > 4 && key.compare(key.size() - 4, 4, ".npy") == 0) key.resize(key.size() - 4);
    // A second member of the same name (appended with zipfile's mode 'a') is what numpy reads; which
    // of the two was meant cannot be told, so neither is taken.
    if (!index_.emplace(key, i).second) fail(path, "holds two arrays named '" + key + "': rewrite it with one");
    keys_.push_back(key);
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
    zip_read_exact(f.f, head.data(), head.size(), key);
    if (head.size() < 10 || (head[6] != 1 && head.size() < 12)) throw Error("not a .npy array (member too short)");
    const size_t len = head[6] == 1 ? (size_t(head[8]) | size_t(head[9]) << 8) + 10
                                    : (size_t(head[8]) | size_t(head[9]) << 8 | size_t(head[10]) << 16 |
                                       size_t(head[11]) << 24) + 12;
    if (len > st.size || len > (1u << 20) + 12) throw Error("truncated .npy header");
    const size_t have = head.size();
    head.resize(len);
    zip_read_exact(f.f, head.data() + have, len - have, key);
    return parse_npy_header(head.data(), head.size());
  } catch (const Error& e) {
    fail(path_, "array '" + key + "': " + e.what());
  }
}

// Reads one whole member into an 8-byte-aligned buffer. Stored and deflated members (all NumPy
// writes) are read raw and inflated with libdeflate, which is 2-3x faster than zlib's streaming
// inflate and checks the CRC at ~10 GB/s; anything else goes through libzip's own decoder.
NpzReader::Member NpzReader::read_member(const std::string& key) const {
  const int64_t idx = member_index(key);
  zip_stat_t st;
  if (zip_stat_index(Z(zip_), zip_uint64_t(idx), 0, &st) != 0) fail(path_, "cannot stat '" + key + "'");
  const uint64_t need = (st.valid & ZIP_STAT_SIZE) ? st.size : 0;
  const uint64_t comp = (st.valid & ZIP_STAT_COMP_SIZE) ? st.comp_size : 0;
  if (comp > file_size_)
    fail(path_, "array '" + key + "' claims " + std::to_string(comp) + " compressed bytes in a " +
                    std::to_string(file_size_) + "-byte file: the archive is corrupt");
  if ((need > 4096 && (need - 4096) / kMaxDeflateRatio > comp))
    fail(path_, "array '" + key + "' claims " + std::to_string(need) + " bytes from " + std::to_string(comp) +
                    " compressed: refused as a zip bomb");
  if ((st.valid & ZIP_STAT_ENCRYPTION_METHOD) && st.encryption_method != ZIP_EM_NONE)
    fail(path_, "array '" + key + "' is encrypted");
  check_allocation(need, path_ + ": array '" + key + "'");
  Member m;
  m.size = size_t(need);
  m.storage.resize((m.size + 7) / 8 + 1);
  uint8_t* out = m.bytes();
  const bool raw = (st.valid & ZIP_STAT_COMP_METHOD) &&
                   (st.comp_method == ZIP_CM_STORE || st.comp_method == ZIP_CM_DEFLATE);
  try {
    if (raw) {
      ZipFile f{zip_fopen_index(Z(zip_), zip_uint64_t(idx), ZIP_FL_COMPRESSED)};
      if (!f.f) throw Error(std::string("cannot open member: ") + zip_strerror(Z(zip_)));
      if (st.comp_method == ZIP_CM_STORE) {
        if (comp != need) throw Error("stored member sizes disagree");
        zip_read_exact(f.f, out, m.size, key);
      } else {
        std::vector<uint8_t> packed(static_cast<size_t>(comp));
        zip_read_exact(f.f, packed.data(), packed.size(), key);
        struct Free { void operator()(libdeflate_decompressor* d) const { libdeflate_free_decompressor(d); } };
        std::unique_ptr<libdeflate_decompressor, Free> d(libdeflate_alloc_decompressor());
        size_t got = 0;
        const auto rc = libdeflate_deflate_decompress(d.get(), packed.data(), packed.size(), out, m.size, &got);
        if (rc != LIBDEFLATE_SUCCESS || got != m.size)
          throw Error(rc == LIBDEFLATE_SHORT_OUTPUT ? "member is truncated" : "corrupt deflate data");
      }
      if ((st.valid & ZIP_STAT_CRC) && libdeflate_crc32(0, out, m.size) != st.crc)
        throw Error("CRC mismatch: the member is corrupt");
    } else {
      ZipFile f{zip_fopen_index(Z(zip_), zip_uint64_t(idx), 0)};
      if (!f.f) throw Error(std::string("cannot open member: ") + zip_strerror(Z(zip_)));
      zip_read_exact(f.f, out, m.size, key);
      uint8_t tail[4096];  // drain so libzip verifies the CRC
      for (zip_int64_t r; (r = zip_fread(f.f, tail, sizeof tail)) != 0;)
        if (r < 0) throw Error(zip_file_strerror(f.f));
    }
  } catch (const Error& e) {
    fail(path_, "array '" + key + "': " + e.what());
  }
  try {
    m.header = parse_npy_header(out, m.size);
  } catch (const Error& e) {
    fail(path_, "array '" + key + "': " + e.what());
  }
  if (m.header.data_bytes() > m.size - m.header.header_bytes)
    fail(path_, "array '" + key + "': truncated .npy data (header claims " + std::to_string(m.header.data_bytes()) +
                    " bytes, member holds " + std::to_string(m.size - m.header.header_bytes) + ")");
  return m;
}

NdArray NpzReader::read(const std::string& key) const {
  Member m = read_member(key);
  const uint8_t* p = m.bytes() + m.header.header_bytes;
  try {
    return npy_array_from_data(m.header, std::vector<uint8_t>(p, p + m.header.data_bytes()));
  } catch (const Error& e) {
    fail(path_, "array '" + key + "': " + e.what());
  }
}

Raster<double> NpzReader::read_raster_f64(const std::string& key) const {
  const NpyHeader h = header(key);
  if (h.shape.size() != 2 || h.fortran_order || h.big_endian || h.shape[0] > (1 << 30) || h.shape[1] > (1 << 30))
    return to_raster_f64(read(key), key);  // rare layouts: take the general path
  Member m = read_member(key);
  Raster<double> r;
  r.rows = int(h.shape[0]);
  r.cols = int(h.shape[1]);
  const size_t n = size_t(r.rows) * size_t(r.cols);
  const uint8_t* src = m.bytes() + m.header.header_bytes;
  if (h.dtype == DType::F64) {
    // Slide the data to the front of the member buffer and keep it: no second full-size copy.
    std::memmove(m.storage.data(), src, n * 8);
    m.storage.resize(n);
    r.data = std::move(m.storage);
  } else if (h.dtype == DType::F32) {
    r.data.resize(n);
    for (size_t i = 0; i < n; ++i) {
      float f;
      std::memcpy(&f, src + 4 * i, 4);
      r.data[i] = f;
    }
  } else {
    NdArray view;
    view.dtype = h.dtype;
    view.shape = {int64_t(n)};
    view.bytes.assign(src, src + n * dtype_size(h.dtype));
    const std::vector<double> v = view.to_f64();
    r.data.assign(v.begin(), v.end());
  }
  return r;
}

Raster<uint8_t> NpzReader::read_mask(const std::string& key) const {
  const NpyHeader h = header(key);
  if (h.shape.size() != 2 || h.fortran_order || dtype_size(h.dtype) != 1 || h.shape[0] > (1 << 30) ||
      h.shape[1] > (1 << 30))
    return to_mask(read(key), key);
  Member m = read_member(key);
  Raster<uint8_t> r;
  r.rows = int(h.shape[0]);
  r.cols = int(h.shape[1]);
  const uint8_t* src = m.bytes() + m.header.header_bytes;
  r.data.resize(size_t(r.rows) * size_t(r.cols));
  for (size_t i = 0; i < r.data.size(); ++i) r.data[i] = src[i] != 0;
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

void NpzWriter::add_raw_member_for_tests(const std::string& name, const std::string& bytes) {
  members_.emplace_back(name, std::vector<uint8_t>(bytes.begin(), bytes.end()));
}

namespace {
// A member deflated ahead of libzip, which then copies it as it is (its stat gives the method, sizes
// and CRC, as for a member copied compressed from another archive).
struct Deflated {
  const std::vector<uint8_t>* raw = nullptr;
  std::vector<uint8_t> packed;
  uint32_t crc = 0;
  size_t read_at = 0;
  zip_error_t error{};
};

zip_int64_t deflated_source(void* ud, void* data, zip_uint64_t len, zip_source_cmd_t cmd) {
  auto& d = *static_cast<Deflated*>(ud);
  switch (cmd) {
    case ZIP_SOURCE_OPEN:
      d.read_at = 0;
      return 0;
    case ZIP_SOURCE_READ: {
      const size_t n = std::min<size_t>(len, d.packed.size() - d.read_at);
      std::memcpy(data, d.packed.data() + d.read_at, n);
      d.read_at += n;
      return zip_int64_t(n);
    }
    case ZIP_SOURCE_CLOSE:
    case ZIP_SOURCE_FREE:
      return 0;
    case ZIP_SOURCE_STAT: {
      auto* st = static_cast<zip_stat_t*>(data);
      zip_stat_init(st);
      st->size = d.raw->size();
      st->comp_size = d.packed.size();
      st->comp_method = ZIP_CM_DEFLATE;
      st->crc = d.crc;
      st->valid |= ZIP_STAT_SIZE | ZIP_STAT_COMP_SIZE | ZIP_STAT_COMP_METHOD | ZIP_STAT_CRC;
      return sizeof(zip_stat_t);
    }
    case ZIP_SOURCE_ERROR:
      return zip_error_to_data(&d.error, data, len);
    case ZIP_SOURCE_SUPPORTS:
      return zip_source_make_command_bitmap(ZIP_SOURCE_OPEN, ZIP_SOURCE_READ, ZIP_SOURCE_CLOSE, ZIP_SOURCE_STAT,
                                            ZIP_SOURCE_ERROR, ZIP_SOURCE_FREE, -1);
    default:
      zip_error_set(&d.error, ZIP_ER_INVAL, 0);
      return -1;
  }
}

// Each member deflated (level 1) with its CRC, on every core. libdeflate rather than libzip's own
// zlib: 1.8x its speed here (79 vs 43 MB/s on float64 lat/lon, the same ratio), and the members in
// parallel; a 12 Mpx photo's latlon.npz took 5.5 s.
std::vector<Deflated> deflate_members(const std::vector<std::pair<std::string, std::vector<uint8_t>>>& members) {
  std::vector<Deflated> out(members.size());
  std::atomic<size_t> next{0};
  std::mutex failed_lock;
  std::string failed;
  const auto work = [&]() noexcept {  // an allocation that fails is said, not a terminate in a thread
    struct Free { void operator()(libdeflate_compressor* c) const { libdeflate_free_compressor(c); } };
    std::unique_ptr<libdeflate_compressor, Free> c(libdeflate_alloc_compressor(1));
    for (size_t i; (i = next++) < members.size();) try {
      const std::vector<uint8_t>& raw = members[i].second;
      Deflated& d = out[i];
      d.raw = &raw;
      d.crc = libdeflate_crc32(0, raw.data(), raw.size());
      size_t n = 0;
      if (c) {
        d.packed.resize(libdeflate_deflate_compress_bound(c.get(), raw.size()));
        n = libdeflate_deflate_compress(c.get(), raw.data(), raw.size(), d.packed.data(), d.packed.size());
      }
      if (n == 0) {
        const std::lock_guard<std::mutex> hold(failed_lock);
        failed = members[i].first;
      }
      d.packed.resize(n);
      d.packed.shrink_to_fit();
    } catch (const std::exception&) {
      const std::lock_guard<std::mutex> hold(failed_lock);
      failed = members[i].first;
    }
  };
  const size_t threads = std::min<size_t>(members.size(), std::max(1u, std::thread::hardware_concurrency()));
  std::vector<std::thread> pool;
  try {
    pool.reserve(threads);
    for (size_t t = 1; t < threads; ++t) pool.emplace_back(work);
  } catch (...) {  // no more threads: the ones made, and this one, do the rest
  }
  work();
  for (auto& t : pool) t.join();
  if (!failed.empty()) fail("cannot deflate '" + failed + "' (out of memory?)");
  return out;
}
}  // namespace

void NpzWriter::close() {
  // libzip deletes an archive without members on close; an empty .npz is never what a caller meant.
  if (members_.empty()) fail(path_, "refusing to write an .npz without arrays");
  std::vector<Deflated> deflated;
  if (compress_) deflated = deflate_members(members_);
  write_atomically(path_, [&](const std::string& tmp) {
    int err = 0;
    zip_t* z = zip_open(tmp.c_str(), ZIP_CREATE | ZIP_TRUNCATE, &err);
    if (!z) fail(path_, "cannot create archive");
    for (size_t k = 0; k < members_.size(); ++k) {
      const auto& [name, bytes] = members_[k];
      zip_source_t* src = compress_ ? zip_source_function(z, deflated_source, &deflated[k])
                                    : zip_source_buffer(z, bytes.data(), bytes.size(), 0);
      const zip_int64_t i = src ? zip_file_add(z, name.c_str(), src, ZIP_FL_OVERWRITE | ZIP_FL_ENC_UTF_8) : -1;
      if (i < 0) {
        if (src) zip_source_free(src);
        const std::string msg = zip_strerror(z);
        zip_discard(z);
        fail(path_, "cannot add '" + name + "': " + msg);
      }
      // Stored members stay stored (np.savez); deflated ones are copied as deflated above. Level 1:
      // on float64 lat/lon/alt rasters it compresses as well as zlib's default 6 (measured on a
      // 1920x1080 query: 9 vs 10 MB for lat, 8 vs 8 MB for alt) at 3.5x the speed.
      if (!compress_) zip_set_file_compression(z, zip_uint64_t(i), ZIP_CM_STORE, 0);
      // A fixed timestamp (1980-01-01, the zip epoch) makes the same arrays give the same bytes.
      zip_file_set_mtime(z, zip_uint64_t(i), 315532800, 0);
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
