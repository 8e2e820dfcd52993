#pragma once
// NumPy .npz archives (zip, stored or deflated members, zip64) through libzip. Members are read
// one at a time, so a reader touches only the arrays it needs.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "skyreg/io/ndarray.hpp"
#include "skyreg/io/npy.hpp"

namespace skyreg::io {

class NpzReader {
 public:
  explicit NpzReader(const std::string& path);  // throws "path: not a valid .npz ..." etc.
  ~NpzReader();
  NpzReader(const NpzReader&) = delete;
  NpzReader& operator=(const NpzReader&) = delete;

  const std::string& path() const { return path_; }
  // Array names ("lat_deg" for member "lat_deg.npy"), in archive order.
  const std::vector<std::string>& keys() const { return keys_; }
  bool has(const std::string& key) const;
  NpyHeader header(const std::string& key) const;  // reads only the member's first bytes
  NdArray read(const std::string& key) const;
  // A 2-D numeric member straight into doubles: float64 data is read in place, other dtypes are
  // converted in small chunks, so the peak memory is one copy of the result.
  Raster<double> read_raster_f64(const std::string& key) const;
  // A 2-D mask (any 1-byte dtype, or others through read()) as 0/1.
  Raster<uint8_t> read_mask(const std::string& key) const;
  // Claimed uncompressed size of a member (for memory planning).
  size_t member_size(const std::string& key) const;

 private:
  struct Member {  // a whole decompressed member, 8-byte aligned
    Buffer<double> storage;
    size_t size = 0;
    NpyHeader header;
    uint8_t* bytes() { return reinterpret_cast<uint8_t*>(storage.data()); }
  };
  Member read_member(const std::string& key) const;

  std::string path_;
  uint64_t file_size_ = 0;
  void* zip_ = nullptr;  // zip_t*
  std::vector<std::string> keys_;
  std::map<std::string, int64_t> index_;
  int64_t member_index(const std::string& key) const;
};

// Reads every array of an archive.
std::map<std::string, NdArray> read_npz(const std::string& path);

class NpzWriter {
 public:
  // compress: deflate members like np.savez_compressed; otherwise store them like np.savez.
  explicit NpzWriter(std::string path, bool compress = true);
  void add(const std::string& key, NdArray array, bool fortran_order = false);
  // Writes the archive atomically (temporary file, then rename).
  void close();
  // Test hook: adds a member with arbitrary bytes (to build malformed archives).
  void add_raw_member_for_tests(const std::string& name, const std::string& bytes);

 private:
  std::string path_;
  bool compress_;
  std::vector<std::pair<std::string, std::vector<uint8_t>>> members_;
};

}  // namespace skyreg::io
