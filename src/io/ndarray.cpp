#include "skyreg/io/ndarray.hpp"

#include <Eigen/Core>  // Eigen::half, Eigen::bfloat16: well-tested 16-bit float conversions
#include <cstring>
#include <limits>

#include "skyreg/core/error.hpp"

namespace skyreg::io {

size_t dtype_size(DType t) {
  switch (t) {
    case DType::Bool: case DType::I8: case DType::U8: return 1;
    case DType::I16: case DType::U16: case DType::F16: case DType::BF16: return 2;
    case DType::I32: case DType::U32: case DType::F32: return 4;
    case DType::I64: case DType::U64: case DType::F64: return 8;
  }
  return 0;
}

std::string dtype_name(DType t) {
  switch (t) {
    case DType::Bool: return "bool";
    case DType::I8: return "int8";
    case DType::I16: return "int16";
    case DType::I32: return "int32";
    case DType::I64: return "int64";
    case DType::U8: return "uint8";
    case DType::U16: return "uint16";
    case DType::U32: return "uint32";
    case DType::U64: return "uint64";
    case DType::F16: return "float16";
    case DType::BF16: return "bfloat16";
    case DType::F32: return "float32";
    case DType::F64: return "float64";
  }
  return "?";
}

bool dtype_is_float(DType t) { return t == DType::F16 || t == DType::BF16 || t == DType::F32 || t == DType::F64; }

template <> DType dtype_of<bool>() { return DType::Bool; }
template <> DType dtype_of<int8_t>() { return DType::I8; }
template <> DType dtype_of<int16_t>() { return DType::I16; }
template <> DType dtype_of<int32_t>() { return DType::I32; }
template <> DType dtype_of<int64_t>() { return DType::I64; }
template <> DType dtype_of<uint8_t>() { return DType::U8; }
template <> DType dtype_of<uint16_t>() { return DType::U16; }
template <> DType dtype_of<uint32_t>() { return DType::U32; }
template <> DType dtype_of<uint64_t>() { return DType::U64; }
template <> DType dtype_of<float>() { return DType::F32; }
template <> DType dtype_of<double>() { return DType::F64; }

size_t checked_numel(const std::vector<int64_t>& shape, size_t itemsize) {
  size_t n = 1;
  for (int64_t d : shape) {
    if (d < 0) fail("negative dimension in shape");
    if (d != 0 && n > std::numeric_limits<size_t>::max() / size_t(d)) fail("shape overflows the address space");
    n *= size_t(d);
  }
  if (itemsize && n > std::numeric_limits<size_t>::max() / itemsize) fail("shape overflows the address space");
  return n;
}

NdArray::NdArray(DType t, std::vector<int64_t> s) : dtype(t), shape(std::move(s)) {
  bytes.assign(checked_numel(shape, dtype_size(t)) * dtype_size(t), 0);
}

size_t NdArray::numel() const { return checked_numel(shape, 0); }

std::string shape_string(const std::vector<int64_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  if (shape.size() == 1) s += ",";
  return s + ")";
}

std::string NdArray::shape_string() const { return io::shape_string(shape); }

template <class T>
T* NdArray::data() {
  if (dtype_of<T>() != dtype) fail("array is " + dtype_name(dtype) + ", not " + dtype_name(dtype_of<T>()));
  return reinterpret_cast<T*>(bytes.data());
}
template <class T>
const T* NdArray::data() const {
  if (dtype_of<T>() != dtype) fail("array is " + dtype_name(dtype) + ", not " + dtype_name(dtype_of<T>()));
  return reinterpret_cast<const T*>(bytes.data());
}

namespace {
template <class T>
T load(const uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}
}  // namespace

double NdArray::at_f64(size_t i) const {
  const uint8_t* p = bytes.data() + i * dtype_size(dtype);
  switch (dtype) {
    case DType::Bool: return *p ? 1.0 : 0.0;
    case DType::I8: return load<int8_t>(p);
    case DType::I16: return load<int16_t>(p);
    case DType::I32: return load<int32_t>(p);
    case DType::I64: return double(load<int64_t>(p));
    case DType::U8: return *p;
    case DType::U16: return load<uint16_t>(p);
    case DType::U32: return load<uint32_t>(p);
    case DType::U64: return double(load<uint64_t>(p));
    case DType::F16: return double(float(Eigen::half(Eigen::half_impl::raw_uint16_to_half(load<uint16_t>(p)))));
    case DType::BF16:
      return double(float(Eigen::bfloat16(Eigen::bfloat16_impl::raw_uint16_to_bfloat16(load<uint16_t>(p)))));
    case DType::F32: return load<float>(p);
    case DType::F64: return load<double>(p);
  }
  return 0;
}

std::vector<double> NdArray::to_f64() const {
  const size_t n = numel();
  std::vector<double> out(n);
  if (n == 0) return out;  // (memcpy from an empty vector's null pointer is undefined)
  if (dtype == DType::F64) { std::memcpy(out.data(), bytes.data(), n * 8); return out; }
  if (dtype == DType::F32) {
    const float* f = reinterpret_cast<const float*>(bytes.data());
    for (size_t i = 0; i < n; ++i) out[i] = f[i];
    return out;
  }
  for (size_t i = 0; i < n; ++i) out[i] = at_f64(i);
  return out;
}

NdArray NdArray::as_float(DType to) const {
  if (!dtype_is_float(dtype) || !dtype_is_float(to)) throw Error("as_float: " + dtype_name(dtype) + " to " + dtype_name(to));
  if (to == dtype) return *this;
  NdArray out(to, shape);
  const size_t n = numel();
  uint8_t* p = out.bytes.data();
  for (size_t i = 0; i < n; ++i) {
    const double v = at_f64(i);
    switch (to) {
      case DType::F64: std::memcpy(p + 8 * i, &v, 8); break;
      case DType::F32: { const float f = float(v); std::memcpy(p + 4 * i, &f, 4); break; }
      case DType::F16: { const uint16_t h = Eigen::numext::bit_cast<uint16_t>(Eigen::half(float(v))); std::memcpy(p + 2 * i, &h, 2); break; }
      default: { const uint16_t b = Eigen::numext::bit_cast<uint16_t>(Eigen::bfloat16(float(v))); std::memcpy(p + 2 * i, &b, 2); break; }
    }
  }
  return out;
}

std::vector<float> NdArray::to_f32() const {
  const size_t n = numel();
  std::vector<float> out(n);
  if (n == 0) return out;
  if (dtype == DType::F32) { std::memcpy(out.data(), bytes.data(), n * 4); return out; }
  for (size_t i = 0; i < n; ++i) out[i] = float(at_f64(i));
  return out;
}

double NdArray::scalar_f64() const {
  if (numel() != 1) fail("expected a scalar, got shape " + shape_string());
  return at_f64(0);
}

template <class T>
NdArray NdArray::from_vector(const std::vector<T>& v, std::vector<int64_t> s) {
  NdArray a;
  a.dtype = dtype_of<T>();
  a.shape = std::move(s);
  if (checked_numel(a.shape, sizeof(T)) != v.size()) fail("from_vector: shape does not match element count");
  a.bytes.resize(v.size() * sizeof(T));
  if (!v.empty()) std::memcpy(a.bytes.data(), v.data(), a.bytes.size());
  return a;
}

template <class T>
NdArray NdArray::from_raster(const Raster<T>& r) {
  return from_vector(std::vector<T>(r.data.begin(), r.data.end()), {r.rows, r.cols});
}

NdArray NdArray::scalar(double v) {
  NdArray a(DType::F64, {});  // 0-d: one element (written directly: through from_vector GCC 12
  *a.data<double>() = v;      // reports a false -Warray-bounds on the inlined memcpy)
  return a;
}

template bool* NdArray::data<bool>();
template const bool* NdArray::data<bool>() const;
#define SKYREG_INSTANTIATE(T)                                                    \
  template T* NdArray::data<T>();                                                \
  template const T* NdArray::data<T>() const;                                    \
  template NdArray NdArray::from_vector<T>(const std::vector<T>&, std::vector<int64_t>); \
  template NdArray NdArray::from_raster<T>(const Raster<T>&);
SKYREG_INSTANTIATE(int8_t)
SKYREG_INSTANTIATE(int16_t)
SKYREG_INSTANTIATE(int32_t)
SKYREG_INSTANTIATE(int64_t)
SKYREG_INSTANTIATE(uint8_t)
SKYREG_INSTANTIATE(uint16_t)
SKYREG_INSTANTIATE(uint32_t)
SKYREG_INSTANTIATE(uint64_t)
SKYREG_INSTANTIATE(float)
SKYREG_INSTANTIATE(double)
#undef SKYREG_INSTANTIATE

namespace {
void require_2d(const NdArray& a, const std::string& what) {
  if (a.ndim() != 2) fail("'" + what + "' must be 2-D, got shape " + a.shape_string());
  if (a.shape[0] > std::numeric_limits<int>::max() || a.shape[1] > std::numeric_limits<int>::max())
    fail("'" + what + "' is too large: " + a.shape_string());
}
}  // namespace

Raster<double> to_raster_f64(const NdArray& a, const std::string& what) {
  require_2d(a, what);
  Raster<double> r;
  r.rows = int(a.shape[0]);
  r.cols = int(a.shape[1]);
  r.data.resize(a.numel());
  for (size_t i = 0; i < r.data.size(); ++i) r.data[i] = a.at_f64(i);
  return r;
}

Raster<uint8_t> to_mask(const NdArray& a, const std::string& what) {
  require_2d(a, what);
  Raster<uint8_t> r(int(a.shape[0]), int(a.shape[1]));
  const size_t n = r.size();
  if (dtype_size(a.dtype) == 1) {
    for (size_t i = 0; i < n; ++i) r.data[i] = a.bytes[i] != 0;
  } else {
    for (size_t i = 0; i < n; ++i) r.data[i] = a.at_f64(i) != 0;
  }
  return r;
}

}  // namespace skyreg::io
