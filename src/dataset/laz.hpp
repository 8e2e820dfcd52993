#pragma once
// LAZ: LAS point records compressed by LASzip, decoded by skyreg itself because Debian ships no LAZ
// library (neither LASzip, laz-perf nor PDAL). The decoder follows the LASzip format as its reference
// code writes it and gives back the uncompressed records byte for byte, so the LAS reader decodes
// them as it does stored ones.
//
// Read: "pointwise chunked" files (compressor 2, item version 2: point formats 0-3 with extra bytes,
// what LASzip writes for LAS 1.0-1.3) and "layered chunked" files (compressor 3, item versions 3 and 4:
// formats 6-8 with extra bytes, what LAS 1.4 files and COPC hold), with fixed or variable chunks.
// Refused with a clear error: LASzip 1.x's unchunked files (item version 1) and waveform formats.
//
// Every count, size and offset is checked against the file before anything is allocated, records
// are decoded as they are read (memory is one chunk's compressed bytes, whatever its point count),
// and a chunk whose coder runs past its bytes gives a skyreg::Error naming it, never a crash.
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace skyreg::dataset::laz {

// What the "laszip encoded" VLR (record 22204) says.
struct Item {
  uint16_t type = 0, size = 0, version = 0;
};
struct Vlr {
  uint16_t compressor = 0, coder = 0;
  uint8_t version_major = 0, version_minor = 0;
  uint16_t version_revision = 0;
  uint32_t options = 0;
  uint32_t chunk_size = 0;  // points per chunk; 0xFFFFFFFF: variable (the chunk table gives each)
  std::vector<Item> items;
};
constexpr uint32_t kVariableChunks = 0xFFFFFFFFu;

// Throws a skyreg::Error naming `name` when the payload is not a LASzip record.
Vlr parse_vlr(const std::string& payload, const std::string& name);
// "LASzip 3.4r3, layered chunks of 50000 points" (for `skyreg info`).
std::string describe(const Vlr& vlr);

// Reads `size` bytes at `offset` of the file into `dst` (throws when it cannot).
using ReadAt = std::function<void(uint64_t offset, size_t size, uint8_t* dst)>;

class Decoder {
 public:
  // Checks the items against the point format and record length and reads the chunk table.
  // `points_start` is the header's offset to the point data, `data_end` where the point data must
  // end (the first EVLR, or the file's end) and `file_size` the file's size.
  Decoder(const Vlr& vlr, int point_format, int record_length, uint64_t point_count, uint64_t points_start,
          uint64_t data_end, uint64_t file_size, ReadAt read_at, std::string name);
  ~Decoder();
  Decoder(Decoder&&) noexcept;
  Decoder& operator=(Decoder&&) noexcept;

  // Records first..first+n-1, uncompressed, into `out` (n * record_length bytes). Reading in order
  // decodes each record once; reading back restarts its chunk.
  void read(uint64_t first, size_t n, uint8_t* out);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace skyreg::dataset::laz
