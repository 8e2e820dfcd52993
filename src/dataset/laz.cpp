#include "laz.hpp"

#include <algorithm>
#include <array>
#include <cstring>
#include <functional>
#include <sstream>

#include "laz_coder.hpp"
#include "little_endian.hpp"
#include "skyreg/core/error.hpp"

// The format as LASzip (github.com/LASzip/LASzip, Apache-2.0) writes it: the entropy coder of
// laz_coder.hpp and one predictor per point field. Every rule below must match the encoder's bit for
// bit, quirks included (item version 3's stale context, see Channels), or the rest of the chunk
// decodes to garbage.

namespace skyreg::dataset::laz {

namespace {

using le::get_u16;
using le::get_u32;
using le::get_u64;
using le::put_u16;
using le::put_u32;
using le::put_u64;

// Item types of the VLR.
enum : uint16_t { kByte = 0, kPoint10 = 6, kGpsTime11 = 7, kRgb12 = 8, kWave13 = 9, kPoint14 = 10, kRgb14 = 11,
                  kRgbNir14 = 12, kWave14 = 13, kByte14 = 14 };
enum : uint16_t { kPointwise = 1, kPointwiseChunked = 2, kLayeredChunked = 3 };

const char* item_name(uint16_t type) {
  switch (type) {
    case kByte: return "BYTE";
    case kPoint10: return "POINT10";
    case kGpsTime11: return "GPSTIME11";
    case kRgb12: return "RGB12";
    case kWave13: return "WAVEPACKET13";
    case kPoint14: return "POINT14";
    case kRgb14: return "RGB14";
    case kRgbNir14: return "RGBNIR14";
    case kWave14: return "WAVEPACKET14";
    case kByte14: return "BYTE14";
    default: return "unknown";
  }
}

// LASzip's "streaming median" of the last five values (not a true median: its own update rule).
struct Median5 {
  int32_t v[5] = {0, 0, 0, 0, 0};
  bool high = true;
  void init() { *this = Median5{}; }
  int32_t get() const { return v[2]; }
  void add(int32_t x) {
    if (high) {
      if (x < v[2]) {
        v[4] = v[3];
        v[3] = v[2];
        if (x < v[0]) {
          v[2] = v[1];
          v[1] = v[0];
          v[0] = x;
        } else if (x < v[1]) {
          v[2] = v[1];
          v[1] = x;
        } else {
          v[2] = x;
        }
      } else {
        if (x < v[3]) {
          v[4] = v[3];
          v[3] = x;
        } else {
          v[4] = x;
        }
        high = false;
      }
    } else {
      if (v[2] < x) {
        v[0] = v[1];
        v[1] = v[2];
        if (v[4] < x) {
          v[2] = v[3];
          v[3] = v[4];
          v[4] = x;
        } else if (v[3] < x) {
          v[2] = v[3];
          v[3] = x;
        } else {
          v[2] = x;
        }
      } else {
        if (v[1] < x) {
          v[0] = v[1];
          v[1] = x;
        } else {
          v[0] = x;
        }
        high = true;
      }
    }
  }
};

// Context tables of the format (laszip_common_v2.hpp / _v3.hpp).
constexpr uint8_t kNumberReturnMap[8][8] = {
    {15, 14, 13, 12, 11, 10, 9, 8}, {14, 0, 1, 3, 6, 10, 10, 9}, {13, 1, 2, 4, 7, 11, 11, 10},
    {12, 3, 4, 5, 8, 12, 12, 11},   {11, 6, 7, 8, 9, 13, 13, 12}, {10, 10, 11, 12, 13, 14, 14, 13},
    {9, 10, 11, 12, 13, 14, 15, 14}, {8, 9, 10, 11, 12, 13, 14, 15}};
constexpr uint8_t kNumberReturnMap6[16][16] = {
    {0, 1, 2, 3, 4, 5, 3, 4, 4, 5, 5, 5, 5, 5, 5, 5}, {1, 0, 1, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3, 3},
    {2, 1, 2, 4, 4, 4, 4, 4, 4, 4, 4, 3, 3, 3, 3, 3}, {3, 3, 4, 5, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4},
    {4, 3, 4, 4, 5, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4}, {5, 3, 4, 4, 4, 5, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4},
    {3, 3, 4, 4, 4, 4, 5, 4, 4, 4, 4, 4, 4, 4, 4, 4}, {4, 3, 4, 4, 4, 4, 4, 5, 4, 4, 4, 4, 4, 4, 4, 4},
    {4, 3, 4, 4, 4, 4, 4, 4, 5, 4, 4, 4, 4, 4, 4, 4}, {5, 3, 4, 4, 4, 4, 4, 4, 4, 5, 4, 4, 4, 4, 4, 4},
    {5, 3, 4, 4, 4, 4, 4, 4, 4, 4, 5, 4, 4, 4, 4, 4}, {5, 3, 3, 4, 4, 4, 4, 4, 4, 4, 4, 5, 5, 4, 4, 4},
    {5, 3, 3, 4, 4, 4, 4, 4, 4, 4, 4, 5, 5, 5, 4, 4}, {5, 3, 3, 4, 4, 4, 4, 4, 4, 4, 4, 4, 5, 5, 5, 4},
    {5, 3, 3, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 5, 5, 5}, {5, 3, 3, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 4, 5, 5}};
uint32_t return_level(uint32_t n, uint32_t r) { return n > r ? n - r : r - n; }         // 3-bit fields
uint32_t return_level8(uint32_t n, uint32_t r) { return std::min<uint32_t>(return_level(n, r), 7); }
uint8_t fold(int32_t v) { return uint8_t(v & 0xFF); }  // LASzip's U8_FOLD over the sums it folds
uint8_t clamp_u8(int32_t v) { return uint8_t(std::clamp(v, 0, 255)); }

// Lazily made models (LASzip creates them on first use and resets them at each chunk).
template <size_t N>
struct LazyModels {
  std::array<std::unique_ptr<SymbolModel>, N> m;
  uint32_t symbols;
  explicit LazyModels(uint32_t s) : symbols(s) {}
  SymbolModel& operator[](size_t i) {
    if (!m[i]) m[i] = std::make_unique<SymbolModel>(symbols);
    return *m[i];
  }
  void reset() {
    for (auto& p : m) p.reset();
  }
};

// GPS time: a difference to one of four sequences' last time, as a multiple of the last difference or
// coded in full. Item version 2 has one more symbol in each model ("unchanged"), version 3 does not.
struct GpsTime {
  bool v2;
  uint32_t last = 0, next = 0;
  uint64_t time[4] = {0, 0, 0, 0};
  int32_t diff[4] = {0, 0, 0, 0};
  int32_t extreme[4] = {0, 0, 0, 0};
  SymbolModel m_multi, m_0diff;
  IntegerDecoder ic{32, 9};

  static constexpr int32_t kMulti = 500, kMultiMinus = -10;
  static constexpr uint32_t kCodeFull = kMulti - kMultiMinus + 1;  // 511 (version 3's numbering)

  explicit GpsTime(bool version2) : v2(version2), m_multi(version2 ? 516 : 515), m_0diff(version2 ? 6 : 5) {}
  void init(uint64_t first) {
    last = next = 0;
    std::fill(std::begin(time), std::end(time), 0);
    std::fill(std::begin(diff), std::end(diff), 0);
    std::fill(std::begin(extreme), std::end(extreme), 0);
    time[0] = first;
    m_multi.init();
    m_0diff.init();
    ic.init();
  }
  void full(ArithDecoder& d) {
    next = (next + 1) & 3;
    const int32_t high = ic.decompress(d, int32_t(uint32_t(time[last] >> 32)), 8);
    time[next] = uint64_t(uint32_t(high)) << 32 | d.raw_u32();
    last = next;
    diff[last] = 0;
    extreme[last] = 0;
  }
  void add(int32_t d) { time[last] += uint64_t(int64_t(d)); }  // modulo 2^64, as the encoder's int64 sum
  void count_extreme(int32_t d) {
    if (++extreme[last] > 3) {
      diff[last] = d;
      extreme[last] = 0;
    }
  }
  // Returns false when the stream is damaged (endless sequence switches).
  bool read(ArithDecoder& d, int depth = 0) {
    if (depth > 4) return false;
    if (diff[last] == 0) {
      uint32_t s = d.symbol(m_0diff);
      if (v2) {
        if (s == 0) return true;  // unchanged
        --s;
      }
      if (s == 0) {
        diff[last] = ic.decompress(d, 0, 0);
        add(diff[last]);
        extreme[last] = 0;
      } else if (s == 1) {
        full(d);
      } else {
        last = (last + s - 1) & 3;
        return read(d, depth + 1);
      }
      return true;
    }
    uint32_t multi = d.symbol(m_multi);
    if (v2) {
      if (multi == kCodeFull) return true;  // version 2's "unchanged"
      if (multi > kCodeFull) --multi;
    }
    if (multi == 1) {
      add(ic.decompress(d, diff[last], 1));
      extreme[last] = 0;
    } else if (multi < kCodeFull) {
      int32_t g;
      const int32_t dl = diff[last];
      if (multi == 0) {
        g = ic.decompress(d, 0, 7);
        count_extreme(g);
      } else if (int32_t(multi) < kMulti) {
        g = ic.decompress(d, wrap_i32(int64_t(multi) * dl), multi < 10 ? 2 : 3);
      } else if (int32_t(multi) == kMulti) {
        g = ic.decompress(d, wrap_i32(int64_t(kMulti) * dl), 4);
        count_extreme(g);
      } else {
        const int32_t m = kMulti - int32_t(multi);
        if (m > kMultiMinus) {
          g = ic.decompress(d, wrap_i32(int64_t(m) * dl), 5);
        } else {
          g = ic.decompress(d, wrap_i32(int64_t(kMultiMinus) * dl), 6);
          count_extreme(g);
        }
      }
      add(g);
    } else if (multi == kCodeFull) {
      full(d);
    } else {
      last = (last + multi - kCodeFull) & 3;
      return read(d, depth + 1);
    }
    return true;
  }
};

// ============================== pointwise chunked (item version 2) ==============================

struct Point10 {  // formats 0-5's first 20 bytes, kept as they are stored
  ArithDecoder& d;
  uint8_t last[20] = {};
  uint16_t last_intensity[16] = {};
  int32_t last_height[8] = {};
  Median5 mx[16], my[16];
  SymbolModel m_changed{64}, m_scan_angle[2] = {SymbolModel(256), SymbolModel(256)};
  LazyModels<256> m_bit_byte{256}, m_class{256}, m_user{256};
  IntegerDecoder ic_intensity{16, 4}, ic_psid{16, 1}, ic_dx{32, 2}, ic_dy{32, 22}, ic_z{32, 20};

  explicit Point10(ArithDecoder& dec) : d(dec) {}
  void init(const uint8_t* item) {
    for (int i = 0; i < 16; ++i) {
      mx[i].init();
      my[i].init();
      last_intensity[i] = 0;
    }
    std::fill(std::begin(last_height), std::end(last_height), 0);
    m_changed.init();
    m_scan_angle[0].init();
    m_scan_angle[1].init();
    m_bit_byte.reset();
    m_class.reset();
    m_user.reset();
    for (IntegerDecoder* ic : {&ic_intensity, &ic_psid, &ic_dx, &ic_dy, &ic_z}) ic->init();
    std::memcpy(last, item, 20);
    last[12] = last[13] = 0;  // the encoder starts from intensity 0
  }
  void read(uint8_t* item) {
    const uint32_t changed = d.symbol(m_changed);
    if (changed & 32) last[14] = uint8_t(d.symbol(m_bit_byte[last[14]]));
    const uint32_t r = last[14] & 7, n = (last[14] >> 3) & 7;
    const uint32_t m = kNumberReturnMap[n][r], l = return_level(n, r);
    if (changed) {  // unchanged points keep the last point's intensity
      if (changed & 16) last_intensity[m] = uint16_t(ic_intensity.decompress(d, last_intensity[m], m < 3 ? m : 3));
      put_u16(last + 12, last_intensity[m]);
      if (changed & 8) last[15] = uint8_t(d.symbol(m_class[last[15]]));
      if (changed & 4) last[16] = fold(int32_t(d.symbol(m_scan_angle[(last[14] >> 6) & 1])) + last[16]);
      if (changed & 2) last[17] = uint8_t(d.symbol(m_user[last[17]]));
      if (changed & 1) put_u16(last + 18, uint16_t(ic_psid.decompress(d, get_u16(last + 18))));
    }
    int32_t diff = ic_dx.decompress(d, mx[m].get(), n == 1);
    put_u32(last, uint32_t(get_u32(last)) + uint32_t(diff));
    mx[m].add(diff);
    uint32_t k = ic_dx.k();
    diff = ic_dy.decompress(d, my[m].get(), (n == 1) + (k < 20 ? (k & ~1u) : 20));
    put_u32(last + 4, get_u32(last + 4) + uint32_t(diff));
    my[m].add(diff);
    k = (ic_dx.k() + ic_dy.k()) / 2;
    last_height[l] = ic_z.decompress(d, last_height[l], (n == 1) + (k < 18 ? (k & ~1u) : 18));
    put_u32(last + 8, uint32_t(last_height[l]));
    std::memcpy(item, last, 20);
  }
};

struct GpsTime11 {
  ArithDecoder& d;
  GpsTime gps{true};
  explicit GpsTime11(ArithDecoder& dec) : d(dec) {}
  void init(const uint8_t* item) { gps.init(get_u64(item)); }
  bool read(uint8_t* item) {
    const bool ok = gps.read(d);
    put_u64(item, gps.time[gps.last]);
    return ok;
  }
};

// RGB: the low and high bytes of red coded as differences, green and blue predicted from red's change.
// `sym` says which bytes changed (bit 6: the colour is not grey).
void read_rgb(ArithDecoder& d, uint32_t sym, SymbolModel* m, const uint16_t* last, uint16_t* out) {
  out[0] = (sym & 1) ? fold(int32_t(d.symbol(m[0])) + (last[0] & 255)) : (last[0] & 0xFF);
  out[0] |= (sym & 2) ? uint16_t(fold(int32_t(d.symbol(m[1])) + (last[0] >> 8)) << 8) : (last[0] & 0xFF00);
  if (sym & 64) {
    int32_t diff = (out[0] & 0xFF) - (last[0] & 0xFF);
    out[1] = (sym & 4) ? fold(int32_t(d.symbol(m[2])) + clamp_u8(diff + (last[1] & 255))) : (last[1] & 0xFF);
    if (sym & 16) {
      diff = (diff + ((out[1] & 0xFF) - (last[1] & 0xFF))) / 2;
      out[2] = fold(int32_t(d.symbol(m[4])) + clamp_u8(diff + (last[2] & 255)));
    } else {
      out[2] = last[2] & 0xFF;
    }
    diff = (out[0] >> 8) - (last[0] >> 8);
    out[1] |= (sym & 8) ? uint16_t(fold(int32_t(d.symbol(m[3])) + clamp_u8(diff + (last[1] >> 8))) << 8)
                        : (last[1] & 0xFF00);
    if (sym & 32) {
      diff = (diff + ((out[1] >> 8) - (last[1] >> 8))) / 2;
      out[2] |= uint16_t(fold(int32_t(d.symbol(m[5])) + clamp_u8(diff + (last[2] >> 8))) << 8);
    } else {
      out[2] |= last[2] & 0xFF00;
    }
  } else {
    out[1] = out[2] = out[0];
  }
}

struct RgbModels {
  SymbolModel used{128};
  SymbolModel diff[6] = {SymbolModel(256), SymbolModel(256), SymbolModel(256),
                         SymbolModel(256), SymbolModel(256), SymbolModel(256)};
  void init() {
    used.init();
    for (auto& m : diff) m.init();
  }
};

void load_u16s(const uint8_t* p, uint16_t* v, int n) {
  for (int i = 0; i < n; ++i) v[i] = get_u16(p + 2 * i);
}
void store_u16s(uint8_t* p, const uint16_t* v, int n) {
  for (int i = 0; i < n; ++i) put_u16(p + 2 * i, v[i]);
}

struct Rgb12 {
  ArithDecoder& d;
  uint16_t last[3] = {};
  RgbModels m;
  explicit Rgb12(ArithDecoder& dec) : d(dec) {}
  void init(const uint8_t* item) {
    m.init();
    load_u16s(item, last, 3);
  }
  void read(uint8_t* item) {
    uint16_t out[3];
    read_rgb(d, d.symbol(m.used), m.diff, last, out);
    std::memcpy(last, out, sizeof out);
    store_u16s(item, out, 3);
  }
};

struct Byte10 {  // extra bytes, each a difference to its last value
  ArithDecoder& d;
  std::vector<uint8_t> last;
  std::vector<SymbolModel> m;
  Byte10(ArithDecoder& dec, size_t n) : d(dec), last(n), m(n, SymbolModel(256)) {}
  void init(const uint8_t* item) {
    for (auto& x : m) x.init();
    std::memcpy(last.data(), item, last.size());
  }
  void read(uint8_t* item) {
    for (size_t i = 0; i < last.size(); ++i) item[i] = last[i] = fold(last[i] + int32_t(d.symbol(m[i])));
  }
};

// ============================== layered chunked (item versions 3 and 4) ==============================

// One layer: its bytes in the chunk and its decoder. A layer of 0 bytes means the field does not
// change in the chunk (and its decoder is never used).
struct Layer {
  Bytes bytes;
  ArithDecoder d;
  bool changes = false;
  void open(const uint8_t* p, uint32_t n) {
    bytes = Bytes{p, p + n, false};
    d = ArithDecoder{};
    changes = n > 0;
    if (changes) d.init(bytes);
  }
  bool damaged() const { return changes && d.damaged(); }
};

struct P14 {  // a format 6-10 point's first 30 bytes, unpacked
  int32_t x = 0, y = 0, z = 0;
  uint16_t intensity = 0;
  uint8_t return_number = 0, number_of_returns = 0;
  uint8_t class_flags = 0, scanner_channel = 0, scan_direction = 0, edge = 0;
  uint8_t classification = 0, user_data = 0;
  int16_t scan_angle = 0;
  uint16_t point_source = 0;
  uint64_t gps = 0;
  bool gps_time_change = false;

  static P14 from(const uint8_t* r) {
    P14 p;
    p.x = int32_t(get_u32(r));
    p.y = int32_t(get_u32(r + 4));
    p.z = int32_t(get_u32(r + 8));
    p.intensity = get_u16(r + 12);
    p.return_number = r[14] & 15;
    p.number_of_returns = r[14] >> 4;
    p.class_flags = r[15] & 15;
    p.scanner_channel = (r[15] >> 4) & 3;
    p.scan_direction = (r[15] >> 6) & 1;
    p.edge = r[15] >> 7;
    p.classification = r[16];
    p.user_data = r[17];
    p.scan_angle = int16_t(get_u16(r + 18));
    p.point_source = get_u16(r + 20);
    p.gps = get_u64(r + 22);
    return p;
  }
  void to(uint8_t* r) const {
    put_u32(r, uint32_t(x));
    put_u32(r + 4, uint32_t(y));
    put_u32(r + 8, uint32_t(z));
    put_u16(r + 12, intensity);
    r[14] = uint8_t(return_number | number_of_returns << 4);
    r[15] = uint8_t(class_flags | scanner_channel << 4 | scan_direction << 6 | edge << 7);
    r[16] = classification;
    r[17] = user_data;
    put_u16(r + 18, uint16_t(scan_angle));
    put_u16(r + 20, point_source);
    put_u64(r + 22, gps);
  }
};

// The models of one scanner channel.
struct P14Context {
  bool unused = true;
  P14 last;
  uint16_t last_intensity[8] = {};
  Median5 mx[12], my[12];
  int32_t last_z[8] = {};
  SymbolModel m_changed[8] = {SymbolModel(128), SymbolModel(128), SymbolModel(128), SymbolModel(128),
                              SymbolModel(128), SymbolModel(128), SymbolModel(128), SymbolModel(128)};
  SymbolModel m_scanner_channel{3}, m_return_gps_same{13};
  LazyModels<16> m_number_of_returns{16}, m_return_number{16};
  IntegerDecoder ic_dx{32, 2}, ic_dy{32, 22}, ic_z{32, 20};
  LazyModels<64> m_class{256}, m_flags{64}, m_user{256};
  IntegerDecoder ic_intensity{16, 4}, ic_scan_angle{16, 2}, ic_psid{16, 1};
  GpsTime gps{false};

  void init(const P14& from) {
    for (auto& m : m_changed) m.init();
    m_scanner_channel.init();
    m_return_gps_same.init();
    m_number_of_returns.reset();
    m_return_number.reset();
    m_class.reset();
    m_flags.reset();
    m_user.reset();
    for (IntegerDecoder* ic : {&ic_dx, &ic_dy, &ic_z, &ic_intensity, &ic_scan_angle, &ic_psid}) ic->init();
    for (int i = 0; i < 12; ++i) {
      mx[i].init();
      my[i].init();
    }
    std::fill(std::begin(last_z), std::end(last_z), from.z);
    std::fill(std::begin(last_intensity), std::end(last_intensity), from.intensity);
    gps.init(from.gps);
    last = from;
    last.gps_time_change = false;
    unused = false;
  }
};

// The layers of POINT14, in the order of the chunk's size table.
enum { kXY, kZ, kClass, kFlags, kIntensity, kScanAngle, kUser, kSource, kGps, kLayers };

struct Point14 {
  bool v4;
  Layer layer[kLayers];
  std::array<std::unique_ptr<P14Context>, 4> ctx;
  uint32_t current = 0;
  bool bad = false;

  explicit Point14(bool version4) : v4(version4) {}
  P14Context& context(uint32_t c) {
    if (!ctx[c]) ctx[c] = std::make_unique<P14Context>();
    return *ctx[c];
  }
  // `context` goes to the other items: the current scanner channel (in version 3 only when it changed).
  void init(const uint8_t* item, uint32_t& context_out) {
    for (auto& c : ctx)
      if (c) c->unused = true;
    const P14 first = P14::from(item);
    current = first.scanner_channel;
    context_out = current;
    context(current).init(first);
  }
  void read(uint8_t* item, uint32_t& context_out) {
    ArithDecoder& d = layer[kXY].d;
    P14Context* c = &context(current);
    P14* last = &c->last;
    const int lpr = (last->return_number == 1 ? 1 : 0) + (last->return_number >= last->number_of_returns ? 2 : 0) +
                    (last->gps_time_change ? 4 : 0);
    const uint32_t changed = d.symbol(c->m_changed[lpr]);
    if (changed & 64) {
      const uint32_t channel = (current + d.symbol(c->m_scanner_channel) + 1) % 4;
      P14Context& next = context(channel);
      if (next.unused) next.init(*last);
      current = channel;
      context_out = current;
      c = &next;
      last = &c->last;
      last->scanner_channel = uint8_t(channel);
    }
    if (v4) context_out = current;
    const bool source_change = changed & 32, gps_change = changed & 16, angle_change = changed & 8;
    const uint32_t last_n = last->number_of_returns, last_r = last->return_number;
    uint32_t n = last_n;
    if (changed & 4) last->number_of_returns = uint8_t(n = d.symbol(c->m_number_of_returns[last_n]));
    uint32_t r = last_r;
    switch (changed & 3) {
      case 0: break;
      case 1: r = (last_r + 1) % 16; break;
      case 2: r = (last_r + 15) % 16; break;
      default:
        r = gps_change ? d.symbol(c->m_return_number[last_r]) : (last_r + d.symbol(c->m_return_gps_same) + 2) % 16;
    }
    last->return_number = uint8_t(r);
    const uint32_t m = kNumberReturnMap6[n][r], l = return_level8(n, r);
    const int cpr = (r == 1 ? 2 : 0) + (r >= n ? 1 : 0);
    const uint32_t g = gps_change ? 1 : 0;

    int32_t diff = c->ic_dx.decompress(d, c->mx[m << 1 | g].get(), n == 1);
    last->x = wrap_i32(int64_t(last->x) + diff);
    c->mx[m << 1 | g].add(diff);
    uint32_t k = c->ic_dx.k();
    diff = c->ic_dy.decompress(d, c->my[m << 1 | g].get(), (n == 1) + (k < 20 ? (k & ~1u) : 20));
    last->y = wrap_i32(int64_t(last->y) + diff);
    c->my[m << 1 | g].add(diff);
    if (layer[kZ].changes) {
      k = (c->ic_dx.k() + c->ic_dy.k()) / 2;
      last->z = c->last_z[l] = c->ic_z.decompress(layer[kZ].d, c->last_z[l], (n == 1) + (k < 18 ? (k & ~1u) : 18));
    }
    if (layer[kClass].changes) {
      const uint32_t ccc = ((last->classification & 0x1F) << 1) + (cpr == 3 ? 1 : 0);
      last->classification = uint8_t(layer[kClass].d.symbol(c->m_class[ccc]));
    }
    if (layer[kFlags].changes) {
      const uint32_t last_flags = uint32_t(last->edge) << 5 | uint32_t(last->scan_direction) << 4 | last->class_flags;
      const uint32_t flags = layer[kFlags].d.symbol(c->m_flags[last_flags]);
      last->edge = (flags >> 5) & 1;
      last->scan_direction = (flags >> 4) & 1;
      last->class_flags = flags & 15;
    }
    if (layer[kIntensity].changes) {
      uint16_t& li = c->last_intensity[cpr << 1 | g];
      last->intensity = li = uint16_t(c->ic_intensity.decompress(layer[kIntensity].d, li, uint32_t(cpr)));
    }
    if (layer[kScanAngle].changes && angle_change)
      last->scan_angle = int16_t(c->ic_scan_angle.decompress(layer[kScanAngle].d, last->scan_angle, g));
    if (layer[kUser].changes) last->user_data = uint8_t(layer[kUser].d.symbol(c->m_user[last->user_data / 4]));
    if (layer[kSource].changes && source_change)
      last->point_source = uint16_t(c->ic_psid.decompress(layer[kSource].d, last->point_source));
    if (layer[kGps].changes && gps_change) {
      if (!c->gps.read(layer[kGps].d)) bad = true;
      last->gps = c->gps.time[c->gps.last];
    }
    last->to(item);
    last->gps_time_change = gps_change;
  }
  bool damaged() const {
    if (bad) return true;
    for (const Layer& x : layer)
      if (x.damaged()) return true;
    return false;
  }
};

// The items after POINT14 keep one context per scanner channel and switch when POINT14 says. Version
// 3 keeps predicting from (and updating) the previous channel's last value when it switches to a
// channel already used in the chunk; version 4 fixed that. Both are decoded as written.
template <typename Context>
struct Channels {
  bool v4;
  std::array<std::unique_ptr<Context>, 4> ctx;
  uint32_t current = 0;
  Context* last_owner = nullptr;  // whose last value the next point is predicted from

  explicit Channels(bool version4) : v4(version4) {}
  Context& get(uint32_t c) {
    if (!ctx[c]) ctx[c] = std::make_unique<Context>();
    return *ctx[c];
  }
  template <typename Init>
  void start(uint32_t context, Init&& init) {
    for (auto& c : ctx)
      if (c) c->unused = true;
    current = context;
    init(get(current));
    last_owner = &get(current);
  }
  // Returns the context whose models decode this point; last_owner is the one whose value predicts it.
  template <typename Init>
  Context& at(uint32_t context, Init&& init_from) {
    Context* owner = &get(current);
    if (current != context) {
      current = context;
      Context& next = get(current);
      if (next.unused) {
        init_from(next, *owner);
        owner = &next;
      } else if (v4) {
        owner = &next;
      }
    }
    last_owner = owner;
    return get(current);
  }
};

struct RgbContext {
  bool unused = true;
  uint16_t last[4] = {};  // R, G, B (, NIR)
  RgbModels rgb;
  SymbolModel nir_used{4}, nir_diff[2] = {SymbolModel(256), SymbolModel(256)};
};

struct Rgb14 {  // RGB14 and RGBNIR14
  bool nir;
  Layer rgb_layer, nir_layer;
  Channels<RgbContext> ch;
  Rgb14(bool with_nir, bool v4) : nir(with_nir), ch(v4) {}
  int values() const { return nir ? 4 : 3; }
  void init_context(RgbContext& c, const uint16_t* from) {
    c.rgb.init();
    c.nir_used.init();
    c.nir_diff[0].init();
    c.nir_diff[1].init();
    std::memcpy(c.last, from, sizeof c.last);
    c.unused = false;
  }
  void init(const uint8_t* item, uint32_t context) {
    uint16_t first[4] = {};
    load_u16s(item, first, values());
    ch.start(context, [&](RgbContext& c) { init_context(c, first); });
  }
  void read(uint8_t* item, uint32_t context) {
    RgbContext& c = ch.at(context, [&](RgbContext& next, RgbContext& from) { init_context(next, from.last); });
    uint16_t* last = ch.last_owner->last;
    uint16_t out[4];
    if (rgb_layer.changes) {
      read_rgb(rgb_layer.d, rgb_layer.d.symbol(c.rgb.used), c.rgb.diff, last, out);
      std::memcpy(last, out, 6);
    } else {
      std::memcpy(out, last, 6);
    }
    if (nir) {
      if (nir_layer.changes) {
        ArithDecoder& d = nir_layer.d;
        const uint32_t sym = d.symbol(c.nir_used);
        out[3] = (sym & 1) ? fold(int32_t(d.symbol(c.nir_diff[0])) + (last[3] & 255)) : (last[3] & 0xFF);
        out[3] |= (sym & 2) ? uint16_t(fold(int32_t(d.symbol(c.nir_diff[1])) + (last[3] >> 8)) << 8)
                            : (last[3] & 0xFF00);
        last[3] = out[3];
      } else {
        out[3] = last[3];
      }
    }
    store_u16s(item, out, values());
  }
  bool damaged() const { return rgb_layer.damaged() || nir_layer.damaged(); }
};

struct ByteContext {
  bool unused = true;
  std::vector<uint8_t> last;
  std::vector<SymbolModel> m;
};

struct Byte14 {
  size_t n;
  std::vector<Layer> layers;
  Channels<ByteContext> ch;
  Byte14(size_t count, bool v4) : n(count), layers(count), ch(v4) {}
  void init_context(ByteContext& c, const uint8_t* from) {
    if (c.m.size() != n) c.m.assign(n, SymbolModel(256));
    for (auto& m : c.m) m.init();
    c.last.assign(from, from + n);
    c.unused = false;
  }
  void init(const uint8_t* item, uint32_t context) {
    ch.start(context, [&](ByteContext& c) { init_context(c, item); });
  }
  void read(uint8_t* item, uint32_t context) {
    ByteContext& c = ch.at(context, [&](ByteContext& next, ByteContext& from) { init_context(next, from.last.data()); });
    std::vector<uint8_t>& last = ch.last_owner->last;
    for (size_t i = 0; i < n; ++i) {
      if (layers[i].changes) last[i] = fold(last[i] + int32_t(layers[i].d.symbol(c.m[i])));
      item[i] = last[i];
    }
  }
  bool damaged() const {
    for (const Layer& l : layers)
      if (l.damaged()) return true;
    return false;
  }
};

// One chunk's records, decoded one at a time (the first as it is stored), from its bytes (`raw`,
// which outlives it): where each item lies in a record, and how many records were given.
class ChunkReader {
 public:
  ChunkReader(const std::vector<Item>& items, const std::vector<uint8_t>& raw, uint64_t points)
      : raw_(raw), points_(points) {
    for (const Item& it : items) {
      offset_.push_back(length_);
      type_.push_back(it.type);
      length_ += it.size;
    }
  }
  virtual ~ChunkReader() = default;
  virtual void next(uint8_t* record) = 0;
  virtual bool damaged() const = 0;

 protected:
  const std::vector<uint8_t>& raw_;
  uint64_t points_, index_ = 0;
  size_t length_ = 0;  // a record's bytes
  std::vector<size_t> offset_;
  std::vector<uint16_t> type_;
};

// Pointwise chunks: the first record stored, then every item's fields from one coder, in item order.
class PointwiseChunk : public ChunkReader {
 public:
  PointwiseChunk(const std::vector<Item>& items, const std::vector<uint8_t>& raw, uint64_t points)
      : ChunkReader(items, raw, points), p10_(d_) {
    for (const Item& it : items) {
      if (it.type == kGpsTime11) gps_ = std::make_unique<GpsTime11>(d_);
      if (it.type == kRgb12) rgb_ = std::make_unique<Rgb12>(d_);
      if (it.type == kByte) extra_ = std::make_unique<Byte10>(d_, it.size);
    }
  }
  void next(uint8_t* r) override {
    if (index_++ == 0) {
      std::memcpy(r, raw_.data(), length_);
      p10_.init(r);
      for (size_t k = 1; k < type_.size(); ++k) {
        if (type_[k] == kGpsTime11) gps_->init(r + offset_[k]);
        else if (type_[k] == kRgb12) rgb_->init(r + offset_[k]);
        else extra_->init(r + offset_[k]);
      }
      in_ = Bytes{raw_.data() + length_, raw_.data() + raw_.size(), false};
      if (points_ > 1) d_.init(in_);  // the coder starts after the first record
      return;
    }
    p10_.read(r);
    for (size_t k = 1; k < type_.size(); ++k) {
      if (type_[k] == kGpsTime11) ok_ &= gps_->read(r + offset_[k]);
      else if (type_[k] == kRgb12) rgb_->read(r + offset_[k]);
      else extra_->read(r + offset_[k]);
    }
  }
  bool damaged() const override { return !ok_ || d_.damaged(); }

 private:
  ArithDecoder d_;
  Bytes in_;
  Point10 p10_;
  std::unique_ptr<GpsTime11> gps_;
  std::unique_ptr<Rgb12> rgb_;
  std::unique_ptr<Byte10> extra_;
  bool ok_ = true;
};

// Layered chunks: the first record, its point count, each item's layer sizes, then the layers, each
// its own coder, in item order.
class LayeredChunk : public ChunkReader {
 public:
  LayeredChunk(const std::vector<Item>& items, bool v4, const std::vector<uint8_t>& raw, uint64_t points,
               const std::function<void(const std::string&)>& damaged)
      : ChunkReader(items, raw, points), p14_(v4) {
    for (const Item& it : items) {
      if (it.type == kRgb14) rgb_ = std::make_unique<Rgb14>(false, v4);
      if (it.type == kRgbNir14) rgb_ = std::make_unique<Rgb14>(true, v4);
      if (it.type == kByte14) extra_ = std::make_unique<Byte14>(it.size, v4);
    }
    if (points == 1) return;  // its layers code nothing
    size_t pos = length_ + 4;
    std::vector<std::vector<uint32_t>> sizes;
    for (const Item& it : items) {
      const size_t layers = it.type == kPoint14 ? size_t(kLayers) : it.type == kRgb14 ? 1 : it.type == kRgbNir14 ? 2 : it.size;
      std::vector<uint32_t> v;
      for (size_t k = 0; k < layers; ++k, pos += 4) {
        if (pos + 4 > raw.size()) damaged("its layer sizes run past its end");
        v.push_back(get_u32(raw.data() + pos));
      }
      sizes.push_back(std::move(v));
    }
    auto open = [&](Layer& layer, uint32_t n) {
      if (n > raw.size() - pos) damaged("a layer runs past its end");
      layer.open(raw.data() + pos, n);
      pos += n;
    };
    for (size_t k = 0; k < items.size(); ++k) {
      const std::vector<uint32_t>& v = sizes[k];
      if (type_[k] == kPoint14)
        for (int j = 0; j < kLayers; ++j) open(p14_.layer[j], v[size_t(j)]);
      if (type_[k] == kRgb14) open(rgb_->rgb_layer, v[0]);
      if (type_[k] == kRgbNir14) {
        open(rgb_->rgb_layer, v[0]);
        open(rgb_->nir_layer, v[1]);
      }
      if (type_[k] == kByte14)
        for (size_t j = 0; j < v.size(); ++j) open(extra_->layers[j], v[j]);
    }
    if (!p14_.layer[kXY].changes) damaged("its coordinate layer is empty");
  }
  void next(uint8_t* r) override {
    uint32_t context = 0;  // as LASzip's reader: version 3 items see channel 0 unless POINT14 switched
    if (index_++ == 0) {
      std::memcpy(r, raw_.data(), length_);
      if (points_ == 1) return;
      p14_.init(r, context);
      for (size_t k = 1; k < type_.size(); ++k) {
        if (type_[k] == kRgb14 || type_[k] == kRgbNir14) rgb_->init(r + offset_[k], context);
        if (type_[k] == kByte14) extra_->init(r + offset_[k], context);
      }
      return;
    }
    p14_.read(r, context);
    for (size_t k = 1; k < type_.size(); ++k) {
      if (type_[k] == kRgb14 || type_[k] == kRgbNir14) rgb_->read(r + offset_[k], context);
      else if (type_[k] == kByte14) extra_->read(r + offset_[k], context);
    }
  }
  bool damaged() const override {
    return p14_.damaged() || (rgb_ && rgb_->damaged()) || (extra_ && extra_->damaged());
  }

 private:
  Point14 p14_;
  std::unique_ptr<Rgb14> rgb_;
  std::unique_ptr<Byte14> extra_;
};

}  // namespace

// ============================== the VLR ==============================

Vlr parse_vlr(const std::string& payload, const std::string& name) {
  const auto* b = reinterpret_cast<const uint8_t*>(payload.data());
  if (payload.size() < 34 || (payload.size() - 34) % 6 != 0)
    fail(name, "damaged LASzip record: " + std::to_string(payload.size()) + " bytes (34 + 6 per item expected)");
  Vlr v;
  v.compressor = get_u16(b);
  v.coder = get_u16(b + 2);
  v.version_major = b[4];
  v.version_minor = b[5];
  v.version_revision = get_u16(b + 6);
  v.options = get_u32(b + 8);
  v.chunk_size = get_u32(b + 12);
  const uint16_t count = get_u16(b + 32);
  if (count == 0 || size_t(count) * 6 + 34 != payload.size())
    fail(name, "damaged LASzip record: it lists " + std::to_string(count) + " items in " +
                   std::to_string(payload.size()) + " bytes");
  for (uint16_t i = 0; i < count; ++i) {
    const uint8_t* p = b + 34 + 6 * i;
    v.items.push_back(Item{get_u16(p), get_u16(p + 2), get_u16(p + 4)});
  }
  return v;
}

std::string describe(const Vlr& v) {
  std::ostringstream s;
  s << "LASzip " << int(v.version_major) << "." << int(v.version_minor) << "r" << v.version_revision << ", ";
  s << (v.compressor == kLayeredChunked ? "layered" : v.compressor == kPointwiseChunked ? "pointwise" : "unchunked");
  if (v.compressor == kPointwiseChunked || v.compressor == kLayeredChunked) {
    if (v.chunk_size == kVariableChunks) s << ", variable chunks";
    else s << ", chunks of " << v.chunk_size << " points";
  }
  s << " (";
  for (size_t i = 0; i < v.items.size(); ++i)
    s << (i ? " " : "") << item_name(v.items[i].type) << " v" << v.items[i].version;
  s << ")";
  return s.str();
}

// ============================== the decoder ==============================

struct Decoder::Impl {
  Vlr vlr;
  int format = 0, record_length = 0;
  uint64_t point_count = 0;
  ReadAt read_at;
  std::string name;
  bool layered = false, v4 = false;
  // Per chunk: its first point's index and byte offset; one entry more than chunks (the ends).
  std::vector<uint64_t> first_point, start;
  // The chunk being read, its bytes and the index of the next record it gives: records are decoded
  // as they are asked for, so memory stays one chunk's compressed bytes whatever its point count.
  std::unique_ptr<ChunkReader> chunk;
  size_t chunk_index = 0;
  uint64_t next_point = 0;
  std::vector<uint8_t> raw;

  void check_items();
  void read_chunk_table(uint64_t points_start, uint64_t data_end, uint64_t file_size);
  void open_chunk(size_t c);
  [[noreturn]] void damaged(size_t c, const std::string& what) const {
    fail(name, "LAZ chunk " + std::to_string(c + 1) + " of " + std::to_string(first_point.size() - 1) +
                   " is damaged (" + what + "); the file is corrupt or truncated");
  }
};

void Decoder::Impl::check_items() {
  const Vlr& v = vlr;
  if (v.coder != 0) fail(name, "LAZ coder " + std::to_string(v.coder) + " is unknown (LASzip has only 0, arithmetic)");
  if (v.compressor == kPointwise)
    fail(name, "is LAZ from LASzip 1.x (unchunked, " + describe(v) +
                   "), which skyreg does not read: recompress it with a current laszip or `pdal translate`");
  if (v.compressor != kPointwiseChunked && v.compressor != kLayeredChunked)
    fail(name, "LAZ compressor " + std::to_string(v.compressor) + " is unknown");
  layered = v.compressor == kLayeredChunked;
  if (layered != (format >= 6))
    fail(name, std::string("LAZ with ") + (layered ? "layered" : "pointwise") + " chunks for point format " +
                   std::to_string(format) + ": LASzip writes layered chunks for formats 6-10 only");
  if (v.chunk_size == 0) fail(name, "LAZ chunk size 0");
  // The items a format's record is made of, in order (extra bytes last).
  std::vector<uint16_t> want;
  const bool has_gps = format == 1 || format >= 3;
  const bool has_rgb = format == 2 || format == 3 || format == 5 || format == 7 || format == 8 || format == 10;
  if (format == 4 || format == 5 || format >= 9)
    fail(name, "LAZ point format " + std::to_string(format) + " has waveform packets, which skyreg does not read");
  if (format < 6) {
    want.push_back(kPoint10);
    if (has_gps) want.push_back(kGpsTime11);
    if (has_rgb) want.push_back(kRgb12);
  } else {
    want.push_back(kPoint14);
    if (format == 8) want.push_back(kRgbNir14);
    else if (has_rgb) want.push_back(kRgb14);
  }
  const uint16_t extra_type = format < 6 ? kByte : kByte14;
  size_t total = 0;
  std::string listed;
  for (const Item& it : v.items) {
    total += it.size;
    listed += std::string(listed.empty() ? "" : " ") + item_name(it.type) + " v" + std::to_string(it.version);
  }
  bool match = v.items.size() == want.size() || (v.items.size() == want.size() + 1 && v.items.back().type == extra_type);
  for (size_t i = 0; match && i < want.size(); ++i) match = v.items[i].type == want[i];
  if (!match || total != size_t(record_length))
    fail(name, "the LASzip record's items (" + listed + ", " + std::to_string(total) +
                   " bytes) do not make up point format " + std::to_string(format) + "'s " +
                   std::to_string(record_length) + "-byte records");
  const uint16_t sizes[15] = {0, 0, 0, 0, 0, 0, 20, 8, 6, 29, 30, 6, 8, 29, 0};
  for (const Item& it : v.items) {
    if (it.type != extra_type && it.size != sizes[it.type])
      fail(name, std::string("LASzip item ") + item_name(it.type) + " has " + std::to_string(it.size) + " bytes");
    if (it.type == extra_type && it.size == 0) fail(name, "LASzip extra-bytes item of 0 bytes");
  }
  for (const Item& it : v.items) {
    const bool ok = layered ? (it.version >= 2 && it.version <= 4) : it.version == 2;
    if (!ok)
      fail(name, std::string("LAZ item ") + item_name(it.type) + " version " + std::to_string(it.version) +
                     " is not one skyreg reads (" + (layered ? "3 and 4" : "2") + " for " +
                     (layered ? "layered" : "pointwise") + " chunks): recompress it with a current laszip");
  }
  if (layered) {
    const uint16_t ver = v.items[0].version;
    for (const Item& it : v.items)
      if ((it.version == 4) != (ver == 4))
        fail(name, "LAZ items mix versions 3 and 4");
    v4 = ver == 4;
  }
}

void Decoder::Impl::read_chunk_table(uint64_t points_start, uint64_t data_end, uint64_t file_size) {
  if (points_start + 8 > data_end) fail(name, "LAZ point data is shorter than its 8-byte chunk table offset");
  uint8_t b8[8];
  read_at(points_start, 8, b8);
  uint64_t table = get_u64(b8);
  const uint64_t chunks_start = points_start + 8;
  if (table == ~uint64_t(0)) {  // written by a streaming writer: the offset is in the file's last 8 bytes
    if (file_size < chunks_start + 8) fail(name, "LAZ chunk table offset missing at the end of the file");
    read_at(file_size - 8, 8, b8);
    table = get_u64(b8);
  }
  if (point_count == 0) {
    first_point = {0};
    start = {chunks_start};
    return;
  }
  if (table < chunks_start || table > file_size || file_size - table < 8)
    fail(name, "the LAZ chunk table is missing (offset " + std::to_string(table) +
                   " lies outside the file): the file is truncated, or its writer was interrupted");
  uint8_t h[8];
  read_at(table, 8, h);
  if (get_u32(h) != 0) fail(name, "LAZ chunk table version " + std::to_string(get_u32(h)) + " is unknown");
  const uint32_t count = get_u32(h + 4);
  const bool variable = vlr.chunk_size == kVariableChunks;
  const uint64_t expected = variable ? 0 : (point_count + vlr.chunk_size - 1) / vlr.chunk_size;
  // Every chunk holds at least its first point uncompressed: that bounds the count by the bytes.
  const uint64_t most = (table - chunks_start) / uint64_t(record_length);
  if (count == 0 || count > point_count || count > most || (!variable && count != expected))
    fail(name, "the LAZ chunk table lists " + std::to_string(count) + " chunks for " + std::to_string(point_count) +
                   " points" + (variable ? "" : " in chunks of " + std::to_string(vlr.chunk_size)));
  // Each entry takes at least one bit, so the table's bytes bound the count (checked by the decoder).
  std::vector<uint8_t> bytes(size_t(std::min<uint64_t>(file_size - table - 8, uint64_t(count) * 20 + 16)));
  read_at(table + 8, bytes.size(), bytes.data());
  Bytes in{bytes.data(), bytes.data() + bytes.size(), false};
  ArithDecoder d;
  d.init(in);
  IntegerDecoder ic(32, 2);
  ic.init();
  first_point.assign(size_t(count) + 1, 0);
  start.assign(size_t(count) + 1, 0);
  start[0] = chunks_start;
  int32_t last_points = 0, last_bytes = 0;
  for (uint32_t i = 1; i <= count; ++i) {
    uint64_t points = 0;
    if (variable) {
      last_points = ic.decompress(d, last_points, 0);
      points = uint32_t(last_points);
    } else {
      points = std::min<uint64_t>(vlr.chunk_size, point_count - first_point[i - 1]);
    }
    last_bytes = ic.decompress(d, last_bytes, 1);
    if (d.damaged()) fail(name, "the LAZ chunk table is damaged (truncated file?)");
    first_point[i] = first_point[i - 1] + points;
    start[i] = start[i - 1] + uint32_t(last_bytes);
    if (points == 0 || first_point[i] > point_count || uint32_t(last_bytes) == 0 || start[i] > table)
      fail(name, "the LAZ chunk table is damaged: chunk " + std::to_string(i) + " has " + std::to_string(points) +
                     " points in " + std::to_string(uint32_t(last_bytes)) + " bytes");
  }
  if (first_point[count] != point_count)
    fail(name, "the LAZ chunk table holds " + std::to_string(first_point[count]) + " points, the header " +
                   std::to_string(point_count));
}

void Decoder::Impl::open_chunk(size_t c) {
  chunk.reset();
  const uint64_t bytes = start[c + 1] - start[c];
  const uint64_t points = first_point[c + 1] - first_point[c];
  // Compressed points never take more than a little over their raw size: anything larger is damage,
  // not something to allocate for.
  if (bytes > points * (uint64_t(record_length) + 16) + 4096)
    damaged(c, std::to_string(bytes) + " bytes for " + std::to_string(points) + " points");
  const size_t rl = size_t(record_length);
  if (bytes < rl + (layered ? 4 : 0)) damaged(c, "shorter than one point");
  raw.resize(size_t(bytes));
  read_at(start[c], raw.size(), raw.data());
  if (layered) {
    const uint32_t count = get_u32(raw.data() + rl);
    if (count != points)
      damaged(c, "it says " + std::to_string(count) + " points, the chunk table " + std::to_string(points));
    chunk = std::make_unique<LayeredChunk>(vlr.items, v4, raw, points, [&](const std::string& w) { damaged(c, w); });
  } else {
    chunk = std::make_unique<PointwiseChunk>(vlr.items, raw, points);
  }
  chunk_index = c;
  next_point = first_point[c];
}

Decoder::Decoder(const Vlr& vlr, int point_format, int record_length, uint64_t point_count, uint64_t points_start,
                 uint64_t data_end, uint64_t file_size, ReadAt read_at, std::string name)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.vlr = vlr;
  m.format = point_format;
  m.record_length = record_length;
  m.point_count = point_count;
  m.read_at = std::move(read_at);
  m.name = std::move(name);
  m.check_items();
  m.read_chunk_table(points_start, data_end, file_size);
}

Decoder::~Decoder() = default;
Decoder::Decoder(Decoder&&) noexcept = default;
Decoder& Decoder::operator=(Decoder&&) noexcept = default;

void Decoder::read(uint64_t first, size_t n, uint8_t* out) {
  Impl& m = *impl_;
  const size_t rl = size_t(m.record_length);
  while (n > 0) {
    if (!m.chunk || first != m.next_point || m.next_point == m.first_point[m.chunk_index + 1]) {
      const size_t c =
          size_t(std::upper_bound(m.first_point.begin(), m.first_point.end(), first) - m.first_point.begin()) - 1;
      if (c >= m.first_point.size() - 1) fail(m.name, "LAZ point " + std::to_string(first) + " is past the last chunk");
      if (!(m.chunk && c == m.chunk_index && first >= m.next_point)) m.open_chunk(c);
    }
    if (m.next_point < first) {  // a seek within the chunk
      std::vector<uint8_t> skipped(rl);
      for (; m.next_point < first; ++m.next_point) m.chunk->next(skipped.data());
    }
    const size_t k = size_t(std::min<uint64_t>(n, m.first_point[m.chunk_index + 1] - first));
    for (size_t i = 0; i < k; ++i) {
      m.chunk->next(out + i * rl);
      // A damaged chunk (or a count no bytes back) is told as its coder runs past its bytes.
      if ((i & 1023) == 1023 && m.chunk->damaged()) m.damaged(m.chunk_index, "its coded points run past its end");
    }
    if (m.chunk->damaged()) m.damaged(m.chunk_index, "its coded points run past its end");
    m.next_point += k;
    out += k * rl;
    first += k;
    n -= k;
  }
}

}  // namespace skyreg::dataset::laz
