#include "skyreg/io/npy.hpp"

#include <algorithm>
#include <cctype>
#include <cstring>
#include <fstream>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__, "skyreg assumes a little-endian host");

namespace {

// A tiny parser for the one Python-literal dict NumPy writes: {'descr': '<f8', 'fortran_order': False,
// 'shape': (3, 4), }. Written by hand because it is 60 lines and the format is fixed; a general Python
// literal parser would be a much larger attack surface for hostile files.
class DictParser {
 public:
  explicit DictParser(const std::string& s) : s_(s) {}

  void parse(NpyHeader& h) {
    bool have_descr = false, have_order = false, have_shape = false;
    expect('{');
    while (true) {
      skip_ws();
      if (peek() == '}') { ++i_; break; }
      const std::string key = parse_string();
      expect(':');
      if (key == "descr") { parse_descr(parse_string(), h); have_descr = true; }
      else if (key == "fortran_order") { h.fortran_order = parse_bool(); have_order = true; }
      else if (key == "shape") { h.shape = parse_shape(); have_shape = true; }
      else throw Error("unexpected key '" + key + "' in .npy header");
      skip_ws();
      if (peek() == ',') { ++i_; continue; }
      expect('}');
      break;
    }
    if (!have_descr || !have_order || !have_shape) throw Error(".npy header lacks descr, fortran_order or shape");
  }

 private:
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void skip_ws() { while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_]))) ++i_; }
  void expect(char c) {
    skip_ws();
    if (peek() != c) throw Error(std::string(".npy header: expected '") + c + "'");
    ++i_;
  }
  std::string parse_string() {
    skip_ws();
    const char q = peek();
    if (q != '\'' && q != '"') throw Error(".npy header: expected a quoted string");
    const size_t end = s_.find(q, i_ + 1);
    if (end == std::string::npos) throw Error(".npy header: unterminated string");
    std::string out = s_.substr(i_ + 1, end - i_ - 1);
    i_ = end + 1;
    return out;
  }
  bool parse_bool() {
    skip_ws();
    if (s_.compare(i_, 4, "True") == 0) { i_ += 4; return true; }
    if (s_.compare(i_, 5, "False") == 0) { i_ += 5; return false; }
    throw Error(".npy header: fortran_order must be True or False");
  }
  std::vector<int64_t> parse_shape() {
    std::vector<int64_t> shape;
    expect('(');
    while (true) {
      skip_ws();
      if (peek() == ')') { ++i_; break; }
      if (!std::isdigit(static_cast<unsigned char>(peek()))) throw Error(".npy header: bad shape");
      int64_t v = 0;
      while (std::isdigit(static_cast<unsigned char>(peek()))) {
        if (v > (int64_t(1) << 52)) throw Error(".npy header: dimension too large");
        v = v * 10 + (s_[i_++] - '0');
      }
      if (peek() == 'L') ++i_;  // Python 2 long literals
      shape.push_back(v);
      if (shape.size() > 32) throw Error(".npy header: more than 32 dimensions");
      skip_ws();
      if (peek() == ',') { ++i_; continue; }
      expect(')');
      break;
    }
    return shape;
  }
  static void parse_descr(const std::string& d, NpyHeader& h) {
    if (d.size() < 2) throw Error(".npy header: unsupported dtype '" + d + "'");
    const char order = d[0];
    std::string code = d.substr(1);
    if (order == '>') h.big_endian = true;
    else if (order != '<' && order != '|' && order != '=') {
      code = d;  // no byte-order character, e.g. 'f8'
    }
    static const std::pair<const char*, DType> table[] = {
        {"b1", DType::Bool}, {"?", DType::Bool}, {"i1", DType::I8}, {"i2", DType::I16}, {"i4", DType::I32},
        {"i8", DType::I64}, {"u1", DType::U8}, {"u2", DType::U16}, {"u4", DType::U32}, {"u8", DType::U64},
        {"f2", DType::F16}, {"f4", DType::F32}, {"f8", DType::F64}};
    for (const auto& [name, t] : table)
      if (code == name) { h.dtype = t; if (dtype_size(t) == 1) h.big_endian = false; return; }
    throw Error(".npy header: unsupported dtype '" + d + "' (supported: b1 i1-i8 u1-u8 f2 f4 f8)");
  }

  const std::string& s_;
  size_t i_ = 0;
};

void byteswap_inplace(std::vector<uint8_t>& b, size_t itemsize) {
  for (size_t i = 0; i + itemsize <= b.size(); i += itemsize) std::reverse(b.begin() + i, b.begin() + i + itemsize);
}

// Fortran-order (column-major) bytes -> C order.
std::vector<uint8_t> fortran_to_c(const std::vector<uint8_t>& src, const std::vector<int64_t>& shape, size_t item) {
  const size_t nd = shape.size();
  const size_t n = checked_numel(shape, item);
  std::vector<uint8_t> dst(src.size());
  std::vector<int64_t> idx(nd, 0);
  std::vector<size_t> fstride(nd, 1);
  for (size_t k = 1; k < nd; ++k) fstride[k] = fstride[k - 1] * size_t(shape[k - 1]);
  for (size_t c = 0; c < n; ++c) {  // walk C order, compute the Fortran offset
    size_t f = 0;
    for (size_t k = 0; k < nd; ++k) f += size_t(idx[k]) * fstride[k];
    std::memcpy(&dst[c * item], &src[f * item], item);
    for (size_t k = nd; k-- > 0;) {
      if (++idx[k] < shape[k]) break;
      idx[k] = 0;
    }
  }
  return dst;
}

}  // namespace

size_t NpyHeader::data_bytes() const { return checked_numel(shape, dtype_size(dtype)) * dtype_size(dtype); }

NpyHeader parse_npy_header(const uint8_t* p, size_t available) {
  static const uint8_t magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (available < 10 || std::memcmp(p, magic, 6) != 0) throw Error("not a .npy array (bad magic)");
  const int major = p[6];
  size_t len = 0, prefix = 0;
  if (major == 1) { len = size_t(p[8]) | size_t(p[9]) << 8; prefix = 10; }
  else if (major == 2 || major == 3) {
    if (available < 12) throw Error("truncated .npy header");
    len = size_t(p[8]) | size_t(p[9]) << 8 | size_t(p[10]) << 16 | size_t(p[11]) << 24;
    prefix = 12;
  } else throw Error(".npy version " + std::to_string(major) + " is not supported");
  if (len > (1u << 20)) throw Error(".npy header is implausibly long");
  if (prefix + len > available) throw Error("truncated .npy header");
  NpyHeader h;
  h.header_bytes = prefix + len;
  const std::string dict(reinterpret_cast<const char*>(p + prefix), len);
  DictParser(dict).parse(h);
  h.data_bytes();  // throws on overflow
  return h;
}

NdArray npy_array_from_data(const NpyHeader& h, std::vector<uint8_t> data) {
  if (data.size() != h.data_bytes()) throw Error("truncated .npy data");
  const size_t item = dtype_size(h.dtype);
  if (h.big_endian && item > 1) byteswap_inplace(data, item);
  NdArray a;
  a.dtype = h.dtype;
  a.shape = h.shape;
  a.bytes = (h.fortran_order && h.shape.size() > 1) ? fortran_to_c(data, h.shape, item) : std::move(data);
  return a;
}

NdArray parse_npy(const uint8_t* p, size_t n) {
  const NpyHeader h = parse_npy_header(p, n);
  const size_t need = h.data_bytes();
  if (n - h.header_bytes < need)
    throw Error("truncated .npy data: header says " + std::to_string(need) + " bytes, " +
                std::to_string(n - h.header_bytes) + " present");
  return npy_array_from_data(h, std::vector<uint8_t>(p + h.header_bytes, p + h.header_bytes + need));
}

namespace {
std::string descr_of(DType t) {
  switch (t) {
    case DType::Bool: return "|b1";
    case DType::I8: return "|i1";
    case DType::U8: return "|u1";
    case DType::I16: return "<i2";
    case DType::I32: return "<i4";
    case DType::I64: return "<i8";
    case DType::U16: return "<u2";
    case DType::U32: return "<u4";
    case DType::U64: return "<u8";
    case DType::F16: return "<f2";
    case DType::F32: return "<f4";
    case DType::F64: return "<f8";
    case DType::BF16: break;
  }
  throw Error("dtype " + dtype_name(t) + " cannot be stored in .npy");
}
}  // namespace

std::vector<uint8_t> serialize_npy(const NdArray& a, bool fortran_order) {
  std::string dict = "{'descr': '" + descr_of(a.dtype) + "', 'fortran_order': " + (fortran_order ? "True" : "False") +
                     ", 'shape': " + a.shape_string() + ", }";
  // Pad with spaces so magic + length + dict + '\n' is a multiple of 64, as NumPy does.
  const size_t prefix = 10;
  size_t total = prefix + dict.size() + 1;
  dict.append((64 - total % 64) % 64, ' ');
  dict += '\n';
  if (dict.size() > 65535) throw Error("shape too long for a version 1.0 .npy header");
  // The header is written into a sized buffer: GCC 12 reports a false -Wstringop-overflow for
  // insert() after reserve() here.
  std::vector<uint8_t> out(prefix + dict.size());
  const uint8_t head[10] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, uint8_t(dict.size() & 0xff), uint8_t(dict.size() >> 8)};
  std::copy(head, head + prefix, out.begin());
  std::copy(dict.begin(), dict.end(), out.begin() + prefix);
  out.reserve(out.size() + a.bytes.size());
  if (fortran_order && a.shape.size() > 1) {
    // C -> Fortran is the Fortran -> C walk of the reversed shape.
    std::vector<int64_t> rev(a.shape.rbegin(), a.shape.rend());
    const auto f = fortran_to_c(a.bytes, rev, dtype_size(a.dtype));
    out.insert(out.end(), f.begin(), f.end());
  } else {
    out.insert(out.end(), a.bytes.begin(), a.bytes.end());
  }
  return out;
}

NdArray read_npy(const std::string& path) {
  const std::string s = read_text_file(path);
  try {
    return parse_npy(reinterpret_cast<const uint8_t*>(s.data()), s.size());
  } catch (const Error& e) {
    fail(path, e.what());
  }
}

void write_npy(const std::string& path, const NdArray& a) {
  const auto bytes = serialize_npy(a);
  write_text_atomically(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace skyreg::io
