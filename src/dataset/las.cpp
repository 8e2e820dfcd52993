#include "skyreg/dataset/las.hpp"

#include <proj.h>
#include <proj_experimental.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "laz.hpp"
#include "little_endian.hpp"

namespace skyreg::dataset {

namespace {

// Standard record lengths of point data formats 0-10 (LAS 1.4 R15, section 2.6).
constexpr int kRecordLength[11] = {20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67};
constexpr size_t kVlrHeader = 54, kEvlrHeader = 60;
constexpr uint64_t kMaxLoadedEvlr = 1u << 20;
constexpr double kUsSurveyFootM = 1200.0 / 3937.0;

using le::get_f32;
using le::get_f64;
using le::get_i32;
using le::get_u16;
using le::get_u32;
using le::get_u64;

struct Out {
  std::string b;
  void u8(uint8_t v) { b.push_back(char(v)); }
  void u16(uint16_t v) { for (int i = 0; i < 2; ++i) b.push_back(char((v >> (8 * i)) & 0xff)); }
  void u32(uint32_t v) { for (int i = 0; i < 4; ++i) b.push_back(char((v >> (8 * i)) & 0xff)); }
  void u64(uint64_t v) { for (int i = 0; i < 8; ++i) b.push_back(char((v >> (8 * i)) & 0xff)); }
  void i32(int32_t v) {
    uint32_t u;
    std::memcpy(&u, &v, 4);
    u32(u);
  }
  void f64(double v) {
    uint64_t u;
    std::memcpy(&u, &v, 8);
    u64(u);
  }
  void f32(float v) {
    uint32_t u;
    std::memcpy(&u, &v, 4);
    u32(u);
  }
  void text(const std::string& s, size_t n) {  // fixed-width, NUL-padded (and cut)
    for (size_t i = 0; i < n; ++i) b.push_back(i < s.size() ? s[i] : '\0');
  }
  void zeros(size_t n) { b.append(n, '\0'); }
};

std::string fixed_text(const uint8_t* p, size_t n) {
  size_t len = 0;
  while (len < n && p[len] != 0) ++len;
  return std::string(reinterpret_cast<const char*>(p), len);
}

std::string version_text(int major, int minor) { return std::to_string(major) + "." + std::to_string(minor); }

// --- PROJ helpers: one context per thread (PROJ objects are not shared between threads), kept for
// the thread's life because a fresh context reopens proj.db, which costs milliseconds per file ---
struct ProjContext {
  PJ_CONTEXT* ctx = proj_context_create();
  ProjContext() { proj_log_level(ctx, PJ_LOG_NONE); }
  ~ProjContext() { proj_context_destroy(ctx); }
  ProjContext(const ProjContext&) = delete;
  ProjContext& operator=(const ProjContext&) = delete;
};
ProjContext& thread_proj() {
  thread_local ProjContext pc;
  return pc;
}
struct Pj {
  PJ* p = nullptr;
  explicit Pj(PJ* q = nullptr) : p(q) {}
  ~Pj() {
    if (p) proj_destroy(p);
  }
  Pj(const Pj&) = delete;
  Pj& operator=(const Pj&) = delete;
  Pj(Pj&& o) noexcept : p(o.p) { o.p = nullptr; }
  Pj& operator=(Pj&& o) noexcept {
    std::swap(p, o.p);
    return *this;
  }
  explicit operator bool() const { return p != nullptr; }
};

int epsg_code_of(const PJ* obj) {
  const char* auth = proj_get_id_auth_name(obj, 0);
  const char* code = proj_get_id_code(obj, 0);
  if (!auth || !code || std::string(auth) != "EPSG") return 0;
  char* end = nullptr;
  const long v = std::strtol(code, &end, 10);
  return (end && *end == '\0' && v > 0 && v < 1000000) ? int(v) : 0;
}

// The CRS a BoundCRS (WKT1 with TOWGS84) wraps; a new reference to `crs` otherwise.
Pj base_crs(PJ_CONTEXT* ctx, const PJ* crs) {
  if (proj_get_type(crs) == PJ_TYPE_BOUND_CRS) return Pj(proj_get_source_crs(ctx, crs));
  return Pj(proj_clone(ctx, crs));
}

// Unit of a CRS axis in metres; 0 for an angular axis, -1 when it cannot be told.
double axis_unit_m(PJ_CONTEXT* ctx, const PJ* crs, int axis) {
  Pj base = base_crs(ctx, crs);
  if (!base) return -1;
  Pj cs(proj_crs_get_coordinate_system(ctx, base.p));
  if (!cs || axis >= proj_cs_get_axis_count(ctx, cs.p)) return -1;
  if (proj_cs_get_type(ctx, cs.p) == PJ_CS_TYPE_ELLIPSOIDAL && axis < 2) return 0;
  double factor = 0;
  if (!proj_cs_get_axis_info(ctx, cs.p, axis, nullptr, nullptr, nullptr, &factor, nullptr, nullptr, nullptr))
    return -1;
  return factor > 0 && std::isfinite(factor) ? factor : -1;
}

bool is_horizontal_crs_type(PJ_TYPE t) {
  return t == PJ_TYPE_PROJECTED_CRS || t == PJ_TYPE_GEOGRAPHIC_2D_CRS || t == PJ_TYPE_GEOGRAPHIC_3D_CRS ||
         t == PJ_TYPE_BOUND_CRS;
}

// GeoTIFF unit codes (EPSG unit of measure codes) in metres; 0 for one we do not know.
double geotiff_unit_m(int code) {
  switch (code) {
    case 9001: return 1.0;
    case 9002: return 0.3048;
    case 9003: return kUsSurveyFootM;
    case 9005: return 0.3047972654;  // Clarke's foot
    case 9036: return 1000.0;
    default: return 0.0;
  }
}

int unit_code_of(double metres) {
  if (std::abs(metres - 1.0) < 1e-12) return 9001;
  if (std::abs(metres - 0.3048) < 1e-12) return 9002;
  if (std::abs(metres - kUsSurveyFootM) < 1e-12) return 9003;
  return 0;
}

// --- CRS from the LASF_Projection records ---
void crs_from_wkt(const std::string& wkt, LasCrs& crs) {
  crs.source = "wkt";
  crs.wkt = wkt;
  ProjContext& pc = thread_proj();
  Pj obj(proj_create(pc.ctx, wkt.c_str()));
  if (!obj) {
    crs.note = "the OGC WKT record is not understood by PROJ";
    return;
  }
  const PJ_TYPE type = proj_get_type(obj.p);
  Pj horizontal, vertical;
  if (type == PJ_TYPE_COMPOUND_CRS) {
    horizontal = Pj(proj_crs_get_sub_crs(pc.ctx, obj.p, 0));
    vertical = Pj(proj_crs_get_sub_crs(pc.ctx, obj.p, 1));
  } else if (type == PJ_TYPE_VERTICAL_CRS) {
    vertical = Pj(proj_clone(pc.ctx, obj.p));
  } else if (is_horizontal_crs_type(type)) {
    horizontal = Pj(proj_clone(pc.ctx, obj.p));
  }
  if (vertical && proj_get_type(vertical.p) == PJ_TYPE_VERTICAL_CRS) {
    crs.vertical_epsg = epsg_code_of(vertical.p);
    const double u = axis_unit_m(pc.ctx, vertical.p, 0);
    if (u > 0) crs.vertical_unit_m = u;
  }
  if (!horizontal || !is_horizontal_crs_type(proj_get_type(horizontal.p))) {
    crs.note = "the OGC WKT record holds no horizontal CRS";
    return;
  }
  crs.horizontal_epsg = epsg_code_of(horizontal.p);
  if (crs.horizontal_epsg) {
    crs.horizontal = "EPSG:" + std::to_string(crs.horizontal_epsg);
  } else if (type == PJ_TYPE_COMPOUND_CRS) {
    const char* w = proj_as_wkt(pc.ctx, horizontal.p, PJ_WKT2_2019, nullptr);
    crs.horizontal = w ? w : "";
  } else {
    crs.horizontal = wkt;
  }
  const double u = axis_unit_m(pc.ctx, horizontal.p, 0);
  crs.linear_unit_m = u >= 0 ? u : 1.0;
  if (!vertical) {
    const double uz = axis_unit_m(pc.ctx, horizontal.p, 2);  // a 3D geographic CRS's height
    if (uz > 0) {
      crs.vertical_unit_m = uz;
    } else {
      crs.vertical_unit_m = crs.linear_unit_m > 0 ? crs.linear_unit_m : 1.0;
      crs.vertical_unit_assumed = true;
    }
  }
}

void crs_from_geokeys(const std::string& name, const std::string& keys, LasCrs& crs) {
  crs.source = "geotiff";
  const auto* d = reinterpret_cast<const uint8_t*>(keys.data());
  if (keys.size() < 8) fail(name, "GeoKeyDirectory record is too short (" + std::to_string(keys.size()) + " bytes)");
  const size_t n = get_u16(d + 6);
  if (8 + 8 * n > keys.size())
    fail(name, "GeoKeyDirectory claims " + std::to_string(n) + " keys but its record holds only " +
                   std::to_string((keys.size() - 8) / 8));
  int model = 0, projected = 0, geographic = 0, linear_units = 0, vertical = 0, vertical_units = 0;
  for (size_t k = 0; k < n; ++k) {
    const uint8_t* e = d + 8 + 8 * k;
    const uint16_t id = get_u16(e), location = get_u16(e + 2), value = get_u16(e + 6);
    if (location != 0) continue;  // the keys used here are all SHORT values held in the directory
    switch (id) {
      case 1024: model = value; break;
      case 2048: geographic = value; break;
      case 3072: projected = value; break;
      case 3076: linear_units = value; break;
      case 4096: vertical = value; break;
      case 4099: vertical_units = value; break;
      default: break;
    }
  }
  ProjContext& pc = thread_proj();
  auto unit_of_epsg = [&](int code, int axis) {
    Pj c(proj_create(pc.ctx, ("EPSG:" + std::to_string(code)).c_str()));
    return c ? axis_unit_m(pc.ctx, c.p, axis) : -1.0;
  };
  const int code = (projected >= 1 && projected <= 32766) ? projected : (geographic >= 1 && geographic <= 32766) ? geographic : 0;
  if (code) {
    crs.horizontal_epsg = code;
    crs.horizontal = "EPSG:" + std::to_string(code);
  } else if (projected == 32767 || geographic == 32767) {
    crs.note = "the GeoTIFF keys define a user-defined CRS (code 32767), which is not supported: give the CRS explicitly";
  } else {
    crs.note = "the GeoTIFF keys name no projected or geographic CRS (model type " + std::to_string(model) + ")";
  }
  const double code_unit = code ? unit_of_epsg(code, 0) : -1.0;
  if (code_unit >= 0) {
    crs.linear_unit_m = code_unit;
    // PROJ places x/y by the EPSG code; a ProjLinearUnits key that says otherwise leaves it open
    // whether x, y and z are in the code's unit or the key's, so the file's CRS is not used.
    // The foot and the US survey foot (2 ppm apart) are one unit here: writers mix them up.
    const double key_unit = geotiff_unit_m(linear_units);
    if (key_unit > 0 && code_unit > 0 && std::abs(key_unit / code_unit - 1) > 1e-5) {
      char b[240];
      std::snprintf(b, sizeof b, "the GeoTIFF keys contradict each other (EPSG:%d is in %.10g m units, ProjLinearUnits "
                    "says %.10g m)", code, code_unit, key_unit);
      crs.note = b;
      crs.horizontal.clear();
      crs.horizontal_epsg = 0;
    }
  } else if (geotiff_unit_m(linear_units) > 0) {
    crs.linear_unit_m = geotiff_unit_m(linear_units);
  }
  if (vertical >= 1 && vertical <= 32766) crs.vertical_epsg = vertical;
  if (geotiff_unit_m(vertical_units) > 0) {
    crs.vertical_unit_m = geotiff_unit_m(vertical_units);
  } else if (crs.vertical_epsg && unit_of_epsg(crs.vertical_epsg, 0) > 0) {
    crs.vertical_unit_m = unit_of_epsg(crs.vertical_epsg, 0);
  } else {
    crs.vertical_unit_m = crs.linear_unit_m > 0 ? crs.linear_unit_m : 1.0;
    crs.vertical_unit_assumed = true;
  }
}

bool is_projection_vlr(const LasVlr& v, uint16_t id) { return v.user_id == "LASF_Projection" && v.record_id == id && v.loaded; }

LasCrs parse_crs(const std::string& name, const LasHeader& h, const std::vector<LasVlr>& vlrs) {
  const LasVlr* wkt = nullptr;
  const LasVlr* keys = nullptr;
  for (const auto& v : vlrs) {
    if (!wkt && is_projection_vlr(v, 2112)) wkt = &v;
    if (!keys && is_projection_vlr(v, 34735)) keys = &v;
  }
  LasCrs crs;
  const bool prefer_wkt = (h.global_encoding & LasHeader::kWkt) != 0 || !keys;
  if (wkt && prefer_wkt) {
    std::string text = wkt->data;
    text = text.substr(0, std::min(text.size(), text.find('\0')));
    crs_from_wkt(text, crs);
  } else if (keys) {
    crs_from_geokeys(name, keys->data, crs);
  }
  return crs;
}

}  // namespace

LasCrs las_crs_from_text(const std::string& text) {
  LasCrs crs;
  crs_from_wkt(text, crs);
  crs.wkt.clear();
  crs.source = "given";
  if (crs.horizontal.empty())
    fail("--las-crs '" + text.substr(0, 80) + "': " +
         (crs.note.find("not understood") != std::string::npos ? "PROJ does not know this CRS" : "it has no horizontal part"));
  return crs;
}

LasCrs resolve_las_crs(const LasCrs& stated, const std::string& if_none, double z_unit_m, bool force) {
  LasCrs crs = stated;
  if ((stated.horizontal.empty() || force) && !if_none.empty()) {
    crs = las_crs_from_text(if_none);
    crs.note = stated.note;
  }
  if (crs.vertical_unit_assumed && z_unit_m > 0) {
    crs.vertical_unit_m = z_unit_m;
    crs.vertical_unit_assumed = false;
  }
  return crs;
}

namespace {
// --- point records ---
void decode_point(const uint8_t* r, int format, const LasHeader& h, LasPoint& p) {
  p = LasPoint{};
  p.x = double(get_i32(r)) * h.scale.x() + h.offset.x();
  p.y = double(get_i32(r + 4)) * h.scale.y() + h.offset.y();
  p.z = double(get_i32(r + 8)) * h.scale.z() + h.offset.z();
  p.intensity = get_u16(r + 12);
  size_t o;
  if (format < 6) {
    const uint8_t b = r[14], c = r[15];
    p.return_number = b & 7;
    p.number_of_returns = (b >> 3) & 7;
    p.scan_direction = (b >> 6) & 1;
    p.edge_of_flight_line = (b >> 7) & 1;
    p.classification = c & 31;
    p.flags = (c >> 5) & 7;  // synthetic, key-point, withheld
    p.scan_angle = int8_t(r[16]);
    p.user_data = r[17];
    p.point_source_id = get_u16(r + 18);
    o = 20;
    if (las_has_gps_time(format)) {
      p.gps_time = get_f64(r + 20);
      o = 28;
    }
  } else {
    const uint8_t b = r[14], c = r[15];
    p.return_number = b & 15;
    p.number_of_returns = b >> 4;
    p.flags = c & 15;
    p.scanner_channel = (c >> 4) & 3;
    p.scan_direction = (c >> 6) & 1;
    p.edge_of_flight_line = (c >> 7) & 1;
    p.classification = r[16];
    p.user_data = r[17];
    p.scan_angle = int16_t(get_u16(r + 18));
    p.point_source_id = get_u16(r + 20);
    p.gps_time = get_f64(r + 22);
    o = 30;
  }
  if (las_has_rgb(format)) {
    p.red = get_u16(r + o);
    p.green = get_u16(r + o + 2);
    p.blue = get_u16(r + o + 4);
    o += 6;
  }
  if (las_has_nir(format)) {
    p.nir = get_u16(r + o);
    o += 2;
  }
  if (las_has_wave_packet(format)) {
    p.wave.descriptor_index = r[o];
    p.wave.byte_offset = get_u64(r + o + 1);
    p.wave.size_bytes = get_u32(r + o + 9);
    p.wave.return_location = get_f32(r + o + 13);
    p.wave.dx = get_f32(r + o + 17);
    p.wave.dy = get_f32(r + o + 21);
    p.wave.dz = get_f32(r + o + 25);
  }
}

// Where a LASzip compatibility-mode record keeps its LAS 1.4 fields (byte offsets in the record).
struct Compatibility {
  size_t scan_angle, returns, classification, flags_channel, nir;
  bool has_nir;
};

// Bytes of an Extra Bytes attribute of `data_type` (LAS 1.4 R15 table 24; 0: `options` bytes).
size_t extra_bytes_size(uint8_t data_type, uint8_t options) {
  static constexpr size_t kBase[11] = {0, 1, 1, 2, 2, 4, 4, 8, 8, 4, 8};
  if (data_type == 0) return options;
  if (data_type <= 10) return kBase[data_type];
  if (data_type <= 30) return kBase[(data_type - 1) % 10 + 1] * (data_type <= 20 ? 2 : 3);  // deprecated tuples
  return 0;
}

// The 1.4 fields of a compatibility-mode record (`r`, as stored) put back into its point.
void restore_compatible_point(const uint8_t* r, const Compatibility& c, LasPoint& p) {
  const int16_t remainder = int16_t(get_u16(r + c.scan_angle));
  const float rank = float(int8_t(r[16]));
  const float angle = rank / 0.006f;  // as LASzip: I16_QUANTIZE(rank / 0.006f) + remainder
  p.scan_angle = int16_t(int16_t(angle >= 0 ? angle + 0.5f : angle - 0.5f) + remainder);
  p.return_number = uint8_t((p.return_number + ((r[c.returns] >> 4) & 15)) & 15);  // 4-bit fields, as LASzip's
  p.number_of_returns = uint8_t((p.number_of_returns + (r[c.returns] & 15)) & 15);
  p.classification = uint8_t(r[c.classification] + p.classification);
  p.scanner_channel = (r[c.flags_channel] >> 1) & 3;
  if (r[c.flags_channel] & 1) p.flags |= LasPoint::kOverlap;
  if (c.has_nir) p.nir = get_u16(r + c.nir);
}

}  // namespace

int las_record_min_length(int f) { return f >= 0 && f <= 10 ? kRecordLength[f] : -1; }
bool las_has_gps_time(int f) { return f == 1 || (f >= 3 && f <= 10); }
bool las_has_rgb(int f) { return f == 2 || f == 3 || f == 5 || f == 7 || f == 8 || f == 10; }
bool las_has_nir(int f) { return f == 8 || f == 10; }
bool las_has_wave_packet(int f) { return f == 4 || f == 5 || f == 9 || f == 10; }

bool LasWavePacket::operator==(const LasWavePacket& o) const {
  return descriptor_index == o.descriptor_index && byte_offset == o.byte_offset && size_bytes == o.size_bytes &&
         return_location == o.return_location && dx == o.dx && dy == o.dy && dz == o.dz;
}

double las_scan_angle_deg(const LasPoint& p, int point_format) {
  return point_format >= 6 ? p.scan_angle * 0.006 : double(p.scan_angle);
}

// ---------------------------------------------------------------------------------------------
// Reader

struct LasReader::Impl {
  std::string name;
  const uint8_t* mem = nullptr;
  std::ifstream file;
  uint64_t size = 0;
  LasHeader header;
  LasCrs crs;
  std::vector<LasVlr> vlrs;
  uint64_t next = 0;
  std::vector<uint8_t> buffer;
  std::unique_ptr<laz::Decoder> laz;  // compressed point records

  // Exactly n bytes at `offset`, or a clear error: callers check bounds first, so this failing
  // means the file changed or could not be read.
  void read_at(uint64_t offset, size_t n, uint8_t* dst) {
    if (offset > size || n > size - offset) fail(name, "read past the end of the file (truncated?)");
    if (n == 0) return;
    if (mem) {
      std::memcpy(dst, mem + offset, n);
      return;
    }
    file.clear();
    file.seekg(std::streamoff(offset));
    if (!file.read(reinterpret_cast<char*>(dst), std::streamsize(n)))
      fail(name, "cannot read " + std::to_string(n) + " bytes at offset " + std::to_string(offset) +
                     " (the file is shorter than it was?)");
  }

  // The records as stored (a compatibility-mode file's differ from the header's 1.4 view).
  int stored_format = 0;
  uint16_t stored_length = 0;
  std::optional<Compatibility> compat;

  void parse();
  void parse_vlrs();
  void restore_compatibility_mode();
};

void LasReader::Impl::parse() {
  if (size < 4) fail(name, "not a LAS file (only " + std::to_string(size) + " bytes)");
  uint8_t h[375] = {};
  read_at(0, 4, h);
  if (std::memcmp(h, "LASF", 4) != 0) fail(name, "not a LAS file (the signature is not \"LASF\")");
  if (size < 227)
    fail(name, "truncated LAS header: the file has " + std::to_string(size) + " bytes, a LAS header needs at least 227");
  read_at(0, size_t(std::min<uint64_t>(size, 375)), h);
  LasHeader& H = header;
  H.version_major = h[24];
  H.version_minor = h[25];
  if (H.version_major != 1 || H.version_minor > 4)
    fail(name, "unsupported LAS version " + version_text(H.version_major, H.version_minor) +
                   " (skyreg reads LAS 1.0 to 1.4)");
  H.file_source_id = get_u16(h + 4);
  H.global_encoding = get_u16(h + 6);
  H.system_id = fixed_text(h + 26, 32);
  H.software = fixed_text(h + 58, 32);
  H.creation_day = get_u16(h + 90);
  H.creation_year = get_u16(h + 92);
  H.header_size = get_u16(h + 94);
  H.offset_to_points = get_u32(h + 96);
  H.vlr_count = get_u32(h + 100);
  const uint8_t raw_format = h[104];
  H.record_length = get_u16(h + 105);
  H.legacy_point_count = get_u32(h + 107);
  for (int i = 0; i < 5; ++i) H.points_by_return[size_t(i)] = get_u32(h + 111 + 4 * i);
  for (int a = 0; a < 3; ++a) {
    H.scale[a] = get_f64(h + 131 + 8 * a);
    H.offset[a] = get_f64(h + 155 + 8 * a);
    H.max[a] = get_f64(h + 179 + 16 * a);
    H.min[a] = get_f64(h + 187 + 16 * a);
  }
  const size_t min_header = H.version_minor >= 4 ? 375 : H.version_minor == 3 ? 235 : 227;
  if (H.header_size < min_header)
    fail(name, "header size " + std::to_string(H.header_size) + " is smaller than LAS " +
                   version_text(1, H.version_minor) + "'s " + std::to_string(min_header) + " bytes");
  if (H.header_size > size)
    fail(name, "truncated LAS header: header size " + std::to_string(H.header_size) + " but the file has " +
                   std::to_string(size) + " bytes");
  if (H.version_minor >= 3) H.waveform_start = get_u64(h + 227);
  if (H.version_minor >= 4) {
    H.evlr_start = get_u64(h + 235);
    H.evlr_count = get_u32(h + 243);
    H.point_count_64 = get_u64(h + 247);
    for (int i = 0; i < 15; ++i) H.points_by_return[size_t(i)] = get_u64(h + 255 + 8 * i);
  }
  // LASzip marks compressed records by setting bit 7 of the format (older versions bit 6 too).
  H.compressed = (raw_format & 0xC0) != 0;
  const uint8_t format = raw_format & (H.compressed ? 0x3F : 0xFF);
  if (format > 10)
    fail(name, "unsupported point data format " + std::to_string(format) + " (LAS defines formats 0 to 10)");
  H.point_format = format;
  if (H.record_length < kRecordLength[format])
    fail(name, "point record length " + std::to_string(H.record_length) + " is shorter than point data format " +
                   std::to_string(format) + "'s " + std::to_string(kRecordLength[format]) + " bytes");
  for (int a = 0; a < 3; ++a) {
    if (!std::isfinite(H.scale[a]) || H.scale[a] == 0)
      fail(name, "invalid scale factor " + std::to_string(H.scale[a]) + " for axis " + "XYZ"[a]);
    if (!std::isfinite(H.offset[a])) fail(name, std::string("invalid offset for axis ") + "XYZ"[a]);
  }
  if (H.offset_to_points < H.header_size)
    fail(name, "offset to point data " + std::to_string(H.offset_to_points) + " lies inside the " +
                   std::to_string(H.header_size) + "-byte header");
  if (H.offset_to_points > size)
    fail(name, "offset to point data " + std::to_string(H.offset_to_points) + " lies past the end of the file (" +
                   std::to_string(size) + " bytes)");
  H.point_count = (H.version_minor >= 4 && H.point_count_64 != 0) ? H.point_count_64 : H.legacy_point_count;
  const uint64_t held = (size - H.offset_to_points) / H.record_length;
  if (!H.compressed && H.point_count > held)
    fail(name, "LAS header claims " + std::to_string(H.point_count) + " points but the file holds only " +
                   std::to_string(held) + " (" + std::to_string(H.record_length) + "-byte records from byte " +
                   std::to_string(H.offset_to_points) + " of " + std::to_string(size) + ")");
  parse_vlrs();
  crs = parse_crs(name, header, vlrs);
  // Waveform packets stored in the file (global encoding bit 1) follow the points: not records.
  const uint64_t end = (H.version_minor >= 4 && H.evlr_count) ? H.evlr_start : size;
  if (H.compressed) {
    const LasVlr* record = nullptr;
    for (const LasVlr& v : vlrs)
      if (v.user_id == "laszip encoded" && v.record_id == 22204 && !v.extended) record = &v;
    if (!record) fail(name, "is marked compressed (LAZ) but has no LASzip record (VLR 22204)");
    const laz::Vlr lz = laz::parse_vlr(record->data, name);
    H.compression = laz::describe(lz);
    laz = std::make_unique<laz::Decoder>(lz, H.point_format, H.record_length, H.point_count, H.offset_to_points,
                                         std::max<uint64_t>(end, H.offset_to_points), size,
                                         [this](uint64_t o, size_t n, uint8_t* d) { read_at(o, n, d); }, name);
  } else if (!(H.global_encoding & 2) && end > H.offset_to_points &&
             (end - H.offset_to_points) / H.record_length > H.point_count) {
    H.uncounted_records = (end - H.offset_to_points) / H.record_length - H.point_count;
  }
  stored_format = H.point_format;
  stored_length = H.record_length;
  restore_compatibility_mode();
}

// LASzip's "compatibility mode" (LAStools wrote LAS 1.4 points so before LASzip 3, for readers of
// LAS 1.2 only): formats 6-10 stored as formats 1, 3, 4 or 5 and five or seven extra bytes named
// "LAS 1.4 ...", with the 1.4 header's counts in a "lascompatible" record. Read back as the 1.4
// points they are (LASzip's own reader does so on request); left as stored, classes over 31, returns
// over 7, scanner channels and the overlap flag would be lost.
void LasReader::Impl::restore_compatibility_mode() {
  LasHeader& H = header;
  const LasVlr* record = nullptr;
  const LasVlr* extra = nullptr;
  for (const LasVlr& v : vlrs) {
    if (v.user_id == "lascompatible" && v.record_id == 22204 && v.loaded) record = &v;
    if (v.user_id == "LASF_Spec" && v.record_id == 4 && v.loaded) extra = &v;
  }
  if (!record || H.version_minor >= 4 || !(H.point_format == 1 || H.point_format == 3 || H.point_format == 4 ||
                                           H.point_format == 5))
    return;
  const std::string why = "is in LASzip's compatibility mode (LAS 1.4 points stored as LAS 1." +
                          std::to_string(H.version_minor) + " format " + std::to_string(H.point_format) + ")";
  // As LASzip's reader: without its record's 156 (or LAS 1.5's 174) bytes or the four attributes it
  // adds, a file is read as stored; that is said.
  const std::string as_stored = "a LASzip compatibility-mode record (lascompatible) without ";
  const std::string stored_as = ": read as stored, LAS 1." + std::to_string(H.version_minor) + " format " +
                                std::to_string(H.point_format);
  if (record->data.size() != 156 && record->data.size() != 174) {
    H.compatibility = as_stored + "its 156 bytes (" + std::to_string(record->data.size()) + ")" + stored_as;
    return;
  }
  // Each attribute's offset in the record (the first of a name, as LASzip), with its type.
  std::map<std::string, std::pair<size_t, uint8_t>> at;
  size_t offset = size_t(kRecordLength[H.point_format]);
  for (size_t i = 0; extra && i + 192 <= extra->data.size(); i += 192) {
    const auto* d = reinterpret_cast<const uint8_t*>(extra->data.data()) + i;
    if (d[2] > 30) fail(name, why + " but its extra bytes have an attribute of reserved data type " + std::to_string(d[2]));
    at.emplace(fixed_text(d + 4, 32), std::pair{offset, d[2]});
    offset += extra_bytes_size(d[2], d[3]);
  }
  if (offset > H.record_length)
    fail(name, why + " but its extra bytes describe more than its " + std::to_string(H.record_length) + "-byte records");
  // The attributes LASzip adds, with the data types it gives them (I16, U8, U8, U8, U16).
  const std::pair<const char*, uint8_t> wanted[] = {{"LAS 1.4 scan angle", 4}, {"LAS 1.4 extended returns", 1},
                                                    {"LAS 1.4 classification", 1}, {"LAS 1.4 flags and channel", 1}};
  for (const auto& [a, type] : wanted) {
    if (!at.count(a)) {
      H.compatibility = as_stored + "its \"" + std::string(a) + "\" extra bytes" + stored_as;
      return;
    }
    if (at[a].second != type)
      fail(name, why + " but its extra bytes give \"" + std::string(a) + "\" data type " + std::to_string(at[a].second) +
                     ", not LASzip's " + std::to_string(type));
  }
  const bool nir = at.count("LAS 1.4 NIR band") > 0;
  if (nir && at["LAS 1.4 NIR band"].second != 3)
    fail(name, why + " but its extra bytes give \"LAS 1.4 NIR band\" data type " +
                   std::to_string(at["LAS 1.4 NIR band"].second) + ", not LASzip's 3");
  compat = Compatibility{at["LAS 1.4 scan angle"].first, at["LAS 1.4 extended returns"].first,
                         at["LAS 1.4 classification"].first, at["LAS 1.4 flags and channel"].first,
                         nir ? at["LAS 1.4 NIR band"].first : 0, nir};
  const uint8_t restored = H.point_format == 1 ? 6 : H.point_format == 3 ? (nir ? 8 : 7) : uint8_t(H.point_format + 5);
  H.compatibility = "LASzip compatibility mode: LAS 1.4 format " + std::to_string(restored) + " stored as LAS 1." +
                    std::to_string(H.version_minor) + " format " + std::to_string(H.point_format) + ", read as 1.4";
  const auto* c = reinterpret_cast<const uint8_t*>(record->data.data());
  H.point_count_64 = get_u64(c + 28);  // after 8 bytes of control, the waveform and EVLR fields
  for (int i = 0; i < 15; ++i) H.points_by_return[size_t(i)] = get_u64(c + 36 + 8 * i);
  if (H.point_count_64 != H.point_count)
    fail(name, why + " but its \"lascompatible\" record counts " + std::to_string(H.point_count_64) +
                   " points, its header " + std::to_string(H.point_count));
  const int length = H.record_length - 5 + 2;  // the five bytes out, the 1.4 record's two more in (NIR stays)
  if (length < kRecordLength[restored])
    fail(name, why + " but its " + std::to_string(H.record_length) + "-byte records cannot hold format " +
                   std::to_string(restored) + "'s " + std::to_string(kRecordLength[restored]) + " bytes");
  H.version_minor = 4;
  H.point_format = restored;
  H.record_length = uint16_t(length);
}

void LasReader::Impl::parse_vlrs() {
  const LasHeader& H = header;
  uint64_t pos = H.header_size;
  // A VLR takes at least 54 bytes, so the bounds checks end this loop long before a huge count matters.
  for (uint32_t i = 0; i < H.vlr_count; ++i) {
    const std::string which = "VLR " + std::to_string(i + 1) + " of " + std::to_string(H.vlr_count);
    if (pos + kVlrHeader > size) fail(name, which + " runs past the end of the file");
    if (pos + kVlrHeader > H.offset_to_points)
      fail(name, which + " runs into the point data at byte " + std::to_string(H.offset_to_points));
    uint8_t vh[kVlrHeader];
    read_at(pos, kVlrHeader, vh);
    LasVlr v;
    v.user_id = fixed_text(vh + 2, 16);
    v.record_id = get_u16(vh + 18);
    v.data_length = get_u16(vh + 20);
    v.description = fixed_text(vh + 22, 32);
    v.data_offset = pos + kVlrHeader;
    const std::string what = which + " (" + v.user_id + " " + std::to_string(v.record_id) + ", " +
                             std::to_string(v.data_length) + " bytes)";
    if (v.data_offset + v.data_length > size) fail(name, what + " runs past the end of the file");
    if (v.data_offset + v.data_length > H.offset_to_points)
      fail(name, what + " runs into the point data at byte " + std::to_string(H.offset_to_points));
    v.data.resize(size_t(v.data_length));
    read_at(v.data_offset, v.data.size(), reinterpret_cast<uint8_t*>(v.data.data()));
    v.loaded = true;
    pos = v.data_offset + v.data_length;
    vlrs.push_back(std::move(v));
  }
  if (H.version_minor < 4 || H.evlr_count == 0) return;
  if (H.evlr_start < H.offset_to_points)
    fail(name, "extended VLRs start at byte " + std::to_string(H.evlr_start) + ", before the point data");
  pos = H.evlr_start;
  for (uint32_t i = 0; i < H.evlr_count; ++i) {
    const std::string which = "extended VLR " + std::to_string(i + 1) + " of " + std::to_string(H.evlr_count);
    if (pos > size || size - pos < kEvlrHeader) fail(name, which + " runs past the end of the file");
    uint8_t vh[kEvlrHeader];
    read_at(pos, kEvlrHeader, vh);
    LasVlr v;
    v.extended = true;
    v.user_id = fixed_text(vh + 2, 16);
    v.record_id = get_u16(vh + 18);
    v.data_length = get_u64(vh + 20);
    v.description = fixed_text(vh + 28, 32);
    v.data_offset = pos + kEvlrHeader;
    if (v.data_length > size - v.data_offset)
      fail(name, which + " (" + v.user_id + " " + std::to_string(v.record_id) + ") claims " +
                     std::to_string(v.data_length) + " bytes, past the end of the file");
    if (v.data_length <= kMaxLoadedEvlr) {
      v.data.resize(size_t(v.data_length));
      read_at(v.data_offset, v.data.size(), reinterpret_cast<uint8_t*>(v.data.data()));
      v.loaded = true;
    }
    pos = v.data_offset + v.data_length;
    vlrs.push_back(std::move(v));
  }
}

LasReader::LasReader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  impl_->name = path;
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) fail(path, "no such file");
  impl_->size = std::filesystem::file_size(path, ec);
  if (ec) fail(path, "cannot read: " + ec.message());
  impl_->file.open(path, std::ios::binary);
  if (!impl_->file) fail(path, "cannot open for reading");
  impl_->parse();
}

LasReader::LasReader(const uint8_t* data, size_t size, const std::string& name) : impl_(std::make_unique<Impl>()) {
  impl_->name = name;
  impl_->mem = data;
  impl_->size = data ? size : 0;
  impl_->parse();
}

LasReader::~LasReader() = default;
LasReader::LasReader(LasReader&&) noexcept = default;
LasReader& LasReader::operator=(LasReader&&) noexcept = default;

const LasHeader& LasReader::header() const { return impl_->header; }
const LasCrs& LasReader::crs() const { return impl_->crs; }
const std::vector<LasVlr>& LasReader::vlrs() const { return impl_->vlrs; }
const std::string& LasReader::name() const { return impl_->name; }
uint64_t LasReader::points_read() const { return impl_->next; }
void LasReader::rewind() { impl_->next = 0; }

size_t LasReader::read(std::vector<LasPoint>& out, size_t max_points) {
  Impl& m = *impl_;
  const LasHeader& H = m.header;
  const size_t n = size_t(std::min<uint64_t>(max_points, H.point_count - m.next));
  out.resize(n);
  // Bytes are fetched in blocks of at most 4096 records, so the raw buffer stays small.
  constexpr size_t kBlock = 4096;
  for (size_t done = 0; done < n;) {
    const size_t k = std::min(kBlock, n - done);
    const size_t rl = m.stored_length;
    m.buffer.resize(k * rl);
    if (m.laz)
      m.laz->read(m.next + done, k, m.buffer.data());
    else
      m.read_at(uint64_t(H.offset_to_points) + (m.next + done) * rl, m.buffer.size(), m.buffer.data());
    for (size_t i = 0; i < k; ++i) {
      decode_point(m.buffer.data() + i * rl, m.stored_format, H, out[done + i]);
      if (m.compat) restore_compatible_point(m.buffer.data() + i * rl, *m.compat, out[done + i]);
    }
    done += k;
  }
  m.next += n;
  return n;
}

LasFile read_las(const std::string& path) {
  LasReader r(path);
  LasFile f{r.header(), r.crs(), r.vlrs(), {}};
  r.read(f.points, size_t(f.header.point_count));  // the count was checked against the file's size
  return f;
}

LasFile read_las(const uint8_t* data, size_t size, const std::string& name) {
  LasReader r(data, size, name);
  LasFile f{r.header(), r.crs(), r.vlrs(), {}};
  r.read(f.points, size_t(f.header.point_count));
  return f;
}

// ---------------------------------------------------------------------------------------------
// Writer

namespace {

struct WriterCrs {
  std::string wkt;  // for LAS 1.4
  std::vector<uint16_t> geokeys;  // for LAS 1.2/1.3: the whole GeoKeyDirectory
};

WriterCrs resolve_writer_crs(const std::string& name, const LasWriteOptions& o) {
  WriterCrs w;
  if (o.crs.empty() && o.vertical_epsg == 0) return w;
  if (o.crs.empty()) fail(name, "a vertical CRS needs a horizontal CRS too");
  ProjContext& pc = thread_proj();
  Pj crs(proj_create(pc.ctx, o.crs.c_str()));
  if (!crs) fail(name, "CRS '" + o.crs.substr(0, 80) + "' is not understood by PROJ");
  Pj horizontal, vertical;
  if (proj_get_type(crs.p) == PJ_TYPE_COMPOUND_CRS) {
    horizontal = Pj(proj_crs_get_sub_crs(pc.ctx, crs.p, 0));
    vertical = Pj(proj_crs_get_sub_crs(pc.ctx, crs.p, 1));
  } else {
    horizontal = Pj(proj_clone(pc.ctx, crs.p));
  }
  if (!horizontal || !is_horizontal_crs_type(proj_get_type(horizontal.p)))
    fail(name, "CRS '" + o.crs.substr(0, 80) + "' is not a projected or geographic CRS");
  if (o.vertical_epsg) {
    Pj v(proj_create(pc.ctx, ("EPSG:" + std::to_string(o.vertical_epsg)).c_str()));
    if (!v || proj_get_type(v.p) != PJ_TYPE_VERTICAL_CRS)
      fail(name, "EPSG:" + std::to_string(o.vertical_epsg) + " is not a vertical CRS");
    if (vertical && epsg_code_of(vertical.p) != o.vertical_epsg)
      fail(name, "the CRS's vertical part and vertical_epsg " + std::to_string(o.vertical_epsg) + " disagree");
    vertical = std::move(v);
  }
  if (o.version_minor >= 4) {
    Pj full;
    if (vertical)
      full = Pj(proj_create_compound_crs(pc.ctx, (std::string(proj_get_name(horizontal.p)) + " + " +
                                                  proj_get_name(vertical.p)).c_str(),
                                         horizontal.p, vertical.p));
    else
      full = Pj(proj_clone(pc.ctx, horizontal.p));
    if (!full) fail(name, "PROJ cannot combine the horizontal and vertical CRS");
    const char* const one_line[] = {"MULTILINE=NO", nullptr};
    const char* text = proj_as_wkt(pc.ctx, full.p, PJ_WKT1_GDAL, one_line);  // what LAS readers expect
    if (!text) text = proj_as_wkt(pc.ctx, full.p, PJ_WKT2_2019, one_line);
    if (!text) fail(name, "PROJ cannot write CRS '" + o.crs.substr(0, 80) + "' as WKT");
    w.wkt = text;
    if (w.wkt.size() + 1 > 65535) fail(name, "the CRS's WKT is too long for a LAS record");
    return w;
  }
  // GeoTIFF keys: an EPSG code for the horizontal CRS, and its unit.
  const int code = epsg_code_of(horizontal.p);
  if (!code || code > 32766)
    fail(name, "CRS '" + o.crs.substr(0, 80) + "' has no EPSG code, which LAS 1." + std::to_string(o.version_minor) +
                   " GeoTIFF keys need: write LAS 1.4 (WKT) instead");
  const bool projected = proj_get_type(base_crs(pc.ctx, horizontal.p).p) == PJ_TYPE_PROJECTED_CRS;
  std::vector<std::pair<uint16_t, uint16_t>> keys;  // (id, value), all SHORT values
  keys.emplace_back(1024, projected ? 1 : 2);     // GTModelTypeGeoKey
  keys.emplace_back(1025, 1);                     // GTRasterTypeGeoKey: PixelIsArea
  if (projected) {
    keys.emplace_back(3072, uint16_t(code));  // ProjectedCSTypeGeoKey
    const int unit = unit_code_of(axis_unit_m(pc.ctx, horizontal.p, 0));
    if (!unit) fail(name, "the linear unit of EPSG:" + std::to_string(code) + " has no GeoTIFF code here");
    keys.emplace_back(3076, uint16_t(unit));  // ProjLinearUnitsGeoKey
  } else {
    keys.emplace_back(2048, uint16_t(code));  // GeographicTypeGeoKey
  }
  if (vertical) {
    const int v = epsg_code_of(vertical.p);
    const int unit = unit_code_of(axis_unit_m(pc.ctx, vertical.p, 0));
    if (!v || v > 32766 || !unit) fail(name, "the vertical CRS cannot be written as GeoTIFF keys");
    keys.emplace_back(4096, uint16_t(v));     // VerticalCSTypeGeoKey
    keys.emplace_back(4099, uint16_t(unit));  // VerticalUnitsGeoKey
  }
  w.geokeys = {1, 1, 0, uint16_t(keys.size())};
  for (const auto& [id, value] : keys) w.geokeys.insert(w.geokeys.end(), {id, 0, 1, value});
  return w;
}

void put_vlr(Out& out, const std::string& user, uint16_t record, const std::string& description,
             const std::string& data) {
  out.u16(0);
  out.text(user, 16);
  out.u16(record);
  out.u16(uint16_t(data.size()));
  out.text(description, 32);
  out.b += data;
}

int32_t quantise(const std::string& name, double v, double offset, double scale, char axis) {
  const double q = std::round((v - offset) / scale);
  if (!(q >= double(std::numeric_limits<int32_t>::min()) && q <= double(std::numeric_limits<int32_t>::max())))
    fail(name, std::string("coordinate ") + axis + " = " + std::to_string(v) +
                   " does not fit the 32-bit LAS integers for its scale and offset");
  return int32_t(q);
}

void encode_point(const std::string& name, const LasPoint& p, int format, const Eigen::Vector3d& scale,
                  const Eigen::Vector3d& offset, int record_length, Out& out) {
  const size_t start = out.b.size();
  out.i32(quantise(name, p.x, offset.x(), scale.x(), 'X'));
  out.i32(quantise(name, p.y, offset.y(), scale.y(), 'Y'));
  out.i32(quantise(name, p.z, offset.z(), scale.z(), 'Z'));
  out.u16(p.intensity);
  if (format < 6) {
    if (p.return_number > 7 || p.number_of_returns > 7)
      fail(name, "return numbers over 7 need point format 6-10");
    if (p.classification > 31) fail(name, "class " + std::to_string(p.classification) + " needs point format 6-10");
    if (p.scan_angle < -128 || p.scan_angle > 127)
      fail(name, "scan angle rank " + std::to_string(p.scan_angle) + " does not fit formats 0-5");
    out.u8(uint8_t(p.return_number | p.number_of_returns << 3 | int(p.scan_direction) << 6 |
                   int(p.edge_of_flight_line) << 7));
    out.u8(uint8_t(p.classification | (p.flags & 7) << 5));
    out.u8(uint8_t(int8_t(p.scan_angle)));
    out.u8(p.user_data);
    out.u16(p.point_source_id);
    if (las_has_gps_time(format)) out.f64(p.gps_time);
  } else {
    if (p.return_number > 15 || p.number_of_returns > 15) fail(name, "return numbers over 15 do not fit LAS");
    if (p.scanner_channel > 3) fail(name, "scanner channel " + std::to_string(p.scanner_channel) + " is over 3");
    out.u8(uint8_t(p.return_number | p.number_of_returns << 4));
    out.u8(uint8_t((p.flags & 15) | p.scanner_channel << 4 | int(p.scan_direction) << 6 |
                   int(p.edge_of_flight_line) << 7));
    out.u8(p.classification);
    out.u8(p.user_data);
    out.u16(uint16_t(p.scan_angle));
    out.u16(p.point_source_id);
    out.f64(p.gps_time);
  }
  if (las_has_rgb(format)) {
    out.u16(p.red);
    out.u16(p.green);
    out.u16(p.blue);
  }
  if (las_has_nir(format)) out.u16(p.nir);
  if (las_has_wave_packet(format)) {
    out.u8(p.wave.descriptor_index);
    out.u64(p.wave.byte_offset);
    out.u32(p.wave.size_bytes);
    out.f32(p.wave.return_location);
    out.f32(p.wave.dx);
    out.f32(p.wave.dy);
    out.f32(p.wave.dz);
  }
  out.zeros(size_t(record_length) - (out.b.size() - start));  // the extra bytes
}

// The header and VLRs; `points` only for the bounds and counts.
std::string encode_header(const std::string& name, const std::vector<LasPoint>& points, const LasWriteOptions& o,
                          const Eigen::Vector3d& offset) {
  const int f = o.point_format, minor = o.version_minor;
  const WriterCrs crs = resolve_writer_crs(name, o);
  Out vlr;
  if (!crs.wkt.empty()) put_vlr(vlr, "LASF_Projection", 2112, "OGC WKT coordinate system", crs.wkt + '\0');
  if (!crs.geokeys.empty()) {
    Out k;
    for (uint16_t v : crs.geokeys) k.u16(v);
    put_vlr(vlr, "LASF_Projection", 34735, "GeoKeyDirectoryTag", k.b);
  }
  const uint32_t vlr_count = uint32_t(!crs.wkt.empty()) + uint32_t(!crs.geokeys.empty()) +
                             uint32_t(o.extra_bytes > 0 && minor >= 4);
  if (o.extra_bytes > 0 && minor >= 4) {  // one "undocumented extra bytes" descriptor (data type 0)
    Out d;
    d.zeros(2);
    d.u8(0);
    d.u8(uint8_t(o.extra_bytes));  // for data type 0, `options` holds the byte count
    d.text("skyreg padding", 32);
    d.zeros(192 - 36 - 32);
    d.text("unused bytes after each record", 32);
    put_vlr(vlr, "LASF_Spec", 4, "Extra Bytes", d.b);
  }
  const uint16_t header_size = minor >= 4 ? 375 : minor == 3 ? 235 : 227;
  const int record_length = kRecordLength[f] + o.extra_bytes;

  // Bounds of the quantised coordinates (as a reader will see them) and counts by return.
  Eigen::Vector3d lo = Eigen::Vector3d::Zero(), hi = Eigen::Vector3d::Zero();
  std::array<uint64_t, 15> by_return{};
  for (size_t i = 0; i < points.size(); ++i) {
    const LasPoint& p = points[i];
    const Eigen::Vector3d v(p.x, p.y, p.z);
    Eigen::Vector3d q;
    for (int a = 0; a < 3; ++a)
      q[a] = double(quantise(name, v[a], offset[a], o.scale[a], "XYZ"[a])) * o.scale[a] + offset[a];
    lo = i ? lo.cwiseMin(q) : q;
    hi = i ? hi.cwiseMax(q) : q;
    if (p.return_number >= 1 && p.return_number <= 15) ++by_return[p.return_number - 1u];
  }
  const uint64_t n = points.size();
  // Legacy counts: formats 0-5 only, and only while they fit 32 bits (LAS 1.4 R15, 2.4).
  const bool legacy_ok = f < 6 && n <= std::numeric_limits<uint32_t>::max();
  if (minor < 4 && n > std::numeric_limits<uint32_t>::max())
    fail(name, "more than 2^32 points need LAS 1.4");

  Out h;
  h.text("LASF", 4);
  h.u16(o.file_source_id);
  uint16_t encoding = o.global_encoding;
  if (minor >= 4)
    encoding |= LasHeader::kWkt;  // 1.4: the CRS is WKT (mandatory for formats 6-10)
  else
    encoding &= uint16_t(~LasHeader::kWkt);
  h.u16(encoding);
  h.zeros(16);  // project GUID
  h.u8(1);
  h.u8(uint8_t(minor));
  h.text(o.system_id, 32);
  h.text(o.software, 32);
  h.u16(o.creation_day);
  h.u16(o.creation_year);
  h.u16(header_size);
  h.u32(uint32_t(header_size + vlr.b.size()));
  h.u32(vlr_count);
  h.u8(uint8_t(f));
  h.u16(uint16_t(record_length));
  h.u32(legacy_ok ? uint32_t(n) : 0);
  for (int r = 0; r < 5; ++r) h.u32(legacy_ok ? uint32_t(by_return[size_t(r)]) : 0);
  for (int a = 0; a < 3; ++a) h.f64(o.scale[a]);
  for (int a = 0; a < 3; ++a) h.f64(offset[a]);
  for (int a = 0; a < 3; ++a) {
    h.f64(hi[a]);
    h.f64(lo[a]);
  }
  if (minor >= 3) h.u64(0);  // no waveform data packets
  if (minor >= 4) {
    h.u64(0);  // no EVLRs
    h.u32(0);
    h.u64(n);
    for (int r = 0; r < 15; ++r) h.u64(by_return[size_t(r)]);
  }
  return h.b + vlr.b;
}

void write_las_stream(std::ostream& out, const std::string& name, const std::vector<LasPoint>& points,
                      const LasWriteOptions& o) {
  const int f = o.point_format, minor = o.version_minor;
  if (minor < 2 || minor > 4) fail(name, "skyreg writes LAS 1.2, 1.3 or 1.4, not 1." + std::to_string(minor));
  if (f < 0 || f > 10) fail(name, "point data format " + std::to_string(f) + " does not exist (0-10)");
  const int needs = f >= 6 ? 4 : f >= 4 ? 3 : 2;
  if (minor < needs)
    fail(name, "point data format " + std::to_string(f) + " needs LAS 1." + std::to_string(needs) + " or later");
  if (o.extra_bytes < 0 || o.extra_bytes > 255) fail(name, "extra_bytes must be 0-255");
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(o.scale[a]) || o.scale[a] <= 0) fail(name, "LAS scale factors must be positive");
  Eigen::Vector3d offset = o.offset;
  if (o.auto_offset) {
    offset.setZero();
    for (size_t i = 0; i < points.size(); ++i) {
      const Eigen::Vector3d v(points[i].x, points[i].y, points[i].z);
      offset = i ? offset.cwiseMin(v) : v;
    }
    offset = offset.array().floor();
  }
  if (!offset.allFinite()) fail(name, "LAS offsets must be finite");
  out << encode_header(name, points, o, offset);
  const int record_length = kRecordLength[f] + o.extra_bytes;
  Out chunk;
  for (size_t i = 0; i < points.size(); ++i) {
    encode_point(name, points[i], f, o.scale, offset, record_length, chunk);
    if (chunk.b.size() >= (1u << 20) || i + 1 == points.size()) {
      out.write(chunk.b.data(), std::streamsize(chunk.b.size()));
      chunk.b.clear();
    }
  }
}

}  // namespace

void write_las(const std::string& path, const std::vector<LasPoint>& points, const LasWriteOptions& options) {
  write_atomically(path, [&](const std::string& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) fail(path, "cannot open for writing");
    write_las_stream(out, path, points, options);
    out.flush();
    if (!out) fail(path, "write failed (disk full?)");
  });
}

std::string las_bytes(const std::vector<LasPoint>& points, const LasWriteOptions& options, const std::string& name) {
  std::ostringstream out;
  write_las_stream(out, name, points, options);
  return out.str();
}

// ---------------------------------------------------------------------------------------------
// Geodetic conversion

namespace {
std::string converter_crs(const LasCrs& crs, const std::string& name) {
  if (crs.horizontal.empty())
    fail(name, "LAS file has no usable CRS" + (crs.note.empty() ? std::string(" (no LASF_Projection record)") : ": " + crs.note));
  return crs.horizontal;
}
}  // namespace

LasGeodeticConverter::LasGeodeticConverter(const LasCrs& crs, const std::string& name, const std::string& target_crs)
    : transform_([&]() -> geo::CrsTransform {
        try {
          return geo::CrsTransform(converter_crs(crs, name), target_crs);
        } catch (const Error& e) {
          if (std::string(e.what()).rfind(name + ":", 0) == 0) throw;
          fail(name, e.what());
        }
      }()),
      vertical_unit_m_(crs.vertical_unit_m > 0 && std::isfinite(crs.vertical_unit_m) ? crs.vertical_unit_m : 1.0) {}

geo::Geodetic LasGeodeticConverter::to_geodetic(double x, double y, double z) const {
  geo::Geodetic g = transform_.to_geodetic(x, y, 0.0);
  g.alt_m = z * vertical_unit_m_;
  return g;
}

std::vector<geo::Geodetic> LasGeodeticConverter::to_geodetic(const std::vector<LasPoint>& points) const {
  std::vector<double> x(points.size()), y(points.size());
  for (size_t i = 0; i < points.size(); ++i) {
    x[i] = points[i].x;
    y[i] = points[i].y;
  }
  transform_.forward(points.size(), x.data(), y.data(), nullptr);
  std::vector<geo::Geodetic> out(points.size());
  for (size_t i = 0; i < points.size(); ++i) out[i] = {y[i], x[i], points[i].z * vertical_unit_m_};
  return out;
}

}  // namespace skyreg::dataset
