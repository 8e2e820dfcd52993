#pragma once
// An n-dimensional array as NPY/NPZ/safetensors store it: a dtype, a shape and C-order bytes in the
// host's (little-endian) byte order. Typed access converts explicitly; nothing reinterprets silently.
#include <cstdint>
#include <string>
#include <vector>

#include "skyreg/core/raster.hpp"

namespace skyreg::io {

enum class DType { Bool, I8, I16, I32, I64, U8, U16, U32, U64, F16, BF16, F32, F64 };

size_t dtype_size(DType t);
std::string dtype_name(DType t);  // numpy-style: "float32", "bool", ...
bool dtype_is_float(DType t);

template <class T>
DType dtype_of();

// A shape as NumPy prints it: "(1080, 1920)", "(3,)".
std::string shape_string(const std::vector<int64_t>& shape);

struct NdArray {
  DType dtype = DType::F64;
  std::vector<int64_t> shape;
  std::vector<uint8_t> bytes;

  NdArray() = default;
  NdArray(DType t, std::vector<int64_t> s);  // zero-filled

  size_t numel() const;
  size_t ndim() const { return shape.size(); }
  std::string shape_string() const;  // "(1080, 1920)": io::shape_string(shape)

  template <class T>
  T* data();
  template <class T>
  const T* data() const;

  // Element i as double / the whole array converted (any dtype, bool -> 0/1, f16/bf16 widened).
  double at_f64(size_t i) const;
  std::vector<double> to_f64() const;
  std::vector<float> to_f32() const;
  double scalar_f64() const;  // for 0-d or 1-element arrays; throws otherwise
  // A float array as another float dtype (F16 / BF16 round to nearest even, as torch's .to() does).
  NdArray as_float(DType to) const;

  template <class T>
  static NdArray from_vector(const std::vector<T>& v, std::vector<int64_t> shape);
  template <class T>
  static NdArray from_raster(const Raster<T>& r);
  static NdArray scalar(double v);
};

// Raster views of 2-D arrays (any numeric dtype); throws with `what` in the message unless ndim == 2.
Raster<double> to_raster_f64(const NdArray& a, const std::string& what);
Raster<uint8_t> to_mask(const NdArray& a, const std::string& what);  // nonzero -> 1

// Element count of a shape, or throws when it overflows (hostile headers).
size_t checked_numel(const std::vector<int64_t>& shape, size_t itemsize);

}  // namespace skyreg::io
