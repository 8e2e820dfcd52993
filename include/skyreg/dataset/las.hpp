#pragma once
// ASPRS LAS 1.0-1.4 point clouds (point data formats 0-10), read and written by skyreg itself: Debian
// ships no LAS library. LAZ (LASzip-compressed) files are read too: formats 0-3 and 6-8 as LASzip 2-3
// and COPC writers make them (src/dataset/laz.hpp says what is refused). Writing is uncompressed.
//
// Every length, count and offset in a file is checked against the file's size before anything is
// allocated, so a hostile or truncated file gives one skyreg::Error ("path: problem"), never a crash
// or a huge allocation. Waveform samples (formats 4, 5, 9, 10) are not read: only the per-point
// wave-packet fields are.
#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "skyreg/geo/crs.hpp"
#include "skyreg/geo/earth_model.hpp"

namespace skyreg::dataset {

// Which optional parts a point data format's record has (the standard layouts of LAS 1.4 R15).
int las_record_min_length(int point_format);  // standard record length; -1 for formats outside 0-10
bool las_has_gps_time(int point_format);      // 1, 3-10
bool las_has_rgb(int point_format);           // 2, 3, 5, 7, 8, 10
bool las_has_nir(int point_format);           // 8, 10
bool las_has_wave_packet(int point_format);   // 4, 5, 9, 10

struct LasWavePacket {
  uint8_t descriptor_index = 0;
  uint64_t byte_offset = 0;  // to the waveform data
  uint32_t size_bytes = 0;
  float return_location = 0;  // picoseconds
  float dx = 0, dy = 0, dz = 0;  // parametric line X(t), Y(t), Z(t)
  bool operator==(const LasWavePacket& o) const;
};

// One point with every standard field. Fields a format lacks read as 0.
struct LasPoint {
  double x = 0, y = 0, z = 0;  // scale and offset applied, in the file's CRS units
  uint16_t intensity = 0;
  uint8_t return_number = 0, number_of_returns = 0;  // 3 bits each in formats 0-5, 4 bits in 6-10
  uint8_t classification = 0;  // low 5 bits of the class byte in formats 0-5, the whole byte in 6-10
  uint8_t flags = 0;           // kSynthetic | kKeyPoint | kWithheld | kOverlap (overlap: formats 6-10 only)
  uint8_t scanner_channel = 0; // formats 6-10, 0-3
  bool scan_direction = false, edge_of_flight_line = false;
  int16_t scan_angle = 0;      // formats 0-5: the rank in whole degrees (int8); 6-10: units of 0.006 degree
  uint8_t user_data = 0;
  uint16_t point_source_id = 0;
  double gps_time = 0;                     // formats with GPS time
  uint16_t red = 0, green = 0, blue = 0;   // formats with RGB
  uint16_t nir = 0;                        // formats 8 and 10
  LasWavePacket wave;                      // formats 4, 5, 9, 10

  static constexpr uint8_t kSynthetic = 1, kKeyPoint = 2, kWithheld = 4, kOverlap = 8;
};

// Degrees of a point's scan angle, whatever the format's encoding.
double las_scan_angle_deg(const LasPoint& p, int point_format);

struct LasHeader {
  uint8_t version_major = 1, version_minor = 2;
  uint16_t file_source_id = 0, global_encoding = 0;
  std::string system_id, software;  // trailing NULs removed
  uint16_t creation_day = 0, creation_year = 0;
  uint16_t header_size = 0;
  uint32_t offset_to_points = 0;
  uint32_t vlr_count = 0;
  uint8_t point_format = 0;
  uint16_t record_length = 0;  // may exceed the format's standard length (extra bytes, skipped)
  uint32_t legacy_point_count = 0;
  uint64_t point_count_64 = 0;  // LAS 1.4 only
  uint64_t point_count = 0;     // the count this reader uses: 1.4's 64-bit count (legacy when that is 0), else legacy
  std::array<uint64_t, 15> points_by_return{};  // 5 legacy entries before 1.4
  Eigen::Vector3d scale = Eigen::Vector3d::Constant(0.001), offset = Eigen::Vector3d::Zero();
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();
  uint64_t waveform_start = 0;  // 1.3+
  uint64_t evlr_start = 0;      // 1.4
  uint32_t evlr_count = 0;      // 1.4
  // Whole point records between the counted ones and the end of the point data (the EVLRs, or the
  // file's end): a header that undercounts its points. Only the counted ones are read.
  uint64_t uncounted_records = 0;
  bool compressed = false;  // LAZ: point_format is the format without LASzip's compression bits
  std::string compression;  // what the LASzip record says ("LASzip 3.4r3, layered, chunks of 50000 points (...)")
  // LASzip's compatibility mode (LAS 1.4 points stored as LAS 1.2/1.3 with extra bytes): said here,
  // and the header and points are given as the 1.4 ones they are.
  std::string compatibility;
  static constexpr uint16_t kGpsAdjustedStandard = 1, kWkt = 16;  // global encoding bits
};

// A (extended) variable length record. Payloads over 1 MiB (waveform data, say) are not loaded.
struct LasVlr {
  std::string user_id, description;
  uint16_t record_id = 0;
  bool extended = false;  // an EVLR after the points (1.4)
  uint64_t data_offset = 0, data_length = 0;
  std::string data;  // the payload, when loaded
  bool loaded = false;
};

// The coordinate reference system from the LASF_Projection records, in a form PROJ understands.
struct LasCrs {
  std::string horizontal;     // "EPSG:3645", or WKT; empty when the file states none we can use
  std::string wkt;            // the OGC WKT record as stored, when there is one
  int horizontal_epsg = 0;    // 0 when not an EPSG code
  int vertical_epsg = 0;      // VerticalCSTypeGeoKey, or the vertical part of a compound WKT; 0 = none
  double linear_unit_m = 1;   // x/y unit in metres (0 for a geographic CRS: degrees)
  double vertical_unit_m = 1; // z unit in metres: 1, 0.3048 (foot) or 1200/3937 (US survey foot), ...
  bool vertical_unit_assumed = false;  // no vertical unit stated: taken from the horizontal one (metre if none)
  std::string source;         // "wkt", "geotiff" or "" (none)
  std::string note;           // why `horizontal` is empty although the file has projection records
};

// A CRS the user gives for files that state none ("EPSG:2263+6360", "EPSG:6344", WKT), through PROJ:
// its horizontal part, and the heights' unit from its vertical part (else the horizontal unit,
// marked assumed). Throws when PROJ finds no horizontal CRS in it.
LasCrs las_crs_from_text(const std::string& text);
// The file's own CRS when it states a usable one; else (or always, with `force`: the file's is
// wrong) the user's `if_none` (when not empty). Then, when no vertical unit is stated, `z_unit_m`
// (metres per unit; 0: the horizontal unit, assumed).
LasCrs resolve_las_crs(const LasCrs& stated, const std::string& if_none, double z_unit_m = 0, bool force = false);

class LasReader {
 public:
  // Opens and checks the header and (E)VLRs (and a LAZ file's chunk table); points are then read in
  // chunks.
  explicit LasReader(const std::string& path);
  // Reads from memory without copying: `data` must outlive the reader. `name` labels errors.
  LasReader(const uint8_t* data, size_t size, const std::string& name = "<memory>");
  ~LasReader();
  LasReader(LasReader&&) noexcept;
  LasReader& operator=(LasReader&&) noexcept;

  const LasHeader& header() const;
  const LasCrs& crs() const;
  const std::vector<LasVlr>& vlrs() const;  // VLRs then EVLRs, in file order
  const std::string& name() const;

  // Replaces `out` by the next up to `max_points` points; returns how many (0 at the end). Memory
  // stays bounded by max_points whatever the file's size.
  size_t read(std::vector<LasPoint>& out, size_t max_points = 65536);
  uint64_t points_read() const;
  void rewind();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct LasFile {
  LasHeader header;
  LasCrs crs;
  std::vector<LasVlr> vlrs;
  std::vector<LasPoint> points;
};

// Every point at once (about 100 bytes of memory per point); big tiles are better streamed with
// LasReader::read or subsampled with sample_las_file (surface.hpp).
LasFile read_las(const std::string& path);
LasFile read_las(const uint8_t* data, size_t size, const std::string& name = "<memory>");

struct LasWriteOptions {
  int version_minor = 4;  // 2, 3 or 4 (LAS 1.x); formats 0-3 need 1.2+, 4-5 need 1.3+, 6-10 need 1.4
  int point_format = 6;
  Eigen::Vector3d scale = Eigen::Vector3d::Constant(0.001);
  // Offset subtracted before scaling; by default the points' minimum, floored to a whole number.
  bool auto_offset = true;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  // CRS: anything PROJ understands; 1.4 stores it as an OGC WKT record, 1.2/1.3 as GeoTIFF keys, which
  // need an EPSG projected or geographic code. A vertical EPSG code may come as "EPSG:h+v" or here.
  std::string crs;
  int vertical_epsg = 0;
  int extra_bytes = 0;  // zero bytes after each standard record, declared in an Extra Bytes VLR
  std::string system_id = "skyreg", software = "skyreg las writer";
  uint16_t file_source_id = 0, creation_day = 0, creation_year = 0;  // fixed values: deterministic output
  uint16_t global_encoding = 0;  // e.g. LasHeader::kGpsAdjustedStandard; the WKT bit is set as needed
};

// Points as a LAS file, atomically (a reader never sees half a file). The same inputs always give
// the same bytes. Values a format cannot hold (a class over 31 in formats 0-5, a coordinate outside
// the 32-bit range for the scale and offset) are refused with an error; fields the format lacks are
// dropped.
void write_las(const std::string& path, const std::vector<LasPoint>& points, const LasWriteOptions& options);
std::string las_bytes(const std::vector<LasPoint>& points, const LasWriteOptions& options,
                      const std::string& name = "<memory>");

// Points -> geodetic latitude/longitude (on the target datum, WGS84 by default) through PROJ, with
// heights converted from the file's vertical unit to metres (US survey foot = 1200/3937 m).
// No vertical datum shift is applied: a height stated over NAVD88 stays an orthometric height (about
// 20-40 m off the ellipsoid in the USA). PROJ could apply the geoid model only with its grids
// (e.g. us_noaa_g2018u0.tif), which this project does not install or assume.
class LasGeodeticConverter {
 public:
  // Throws a skyreg::Error naming `name` when the CRS is missing or PROJ does not understand it
  // (resolve_las_crs first for a CRS given by the user).
  LasGeodeticConverter(const LasCrs& crs, const std::string& name, const std::string& target_crs = "EPSG:4326");
  geo::Geodetic to_geodetic(double x, double y, double z) const;
  // Many points at once; failed points come out as NaN.
  std::vector<geo::Geodetic> to_geodetic(const std::vector<LasPoint>& points) const;
  double vertical_unit_m() const { return vertical_unit_m_; }
  const geo::CrsTransform& transform() const { return transform_; }

 private:
  geo::CrsTransform transform_;
  double vertical_unit_m_;
};

}  // namespace skyreg::dataset
