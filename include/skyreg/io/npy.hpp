#pragma once
// NumPy .npy format (versions 1.0, 2.0, 3.0): little- and big-endian numeric dtypes f2 f4 f8 i1..i8
// u1..u8 b1, C and Fortran order. Arrays are returned in C order, host byte order.
#include <cstdint>
#include <string>
#include <vector>

#include "skyreg/io/ndarray.hpp"

namespace skyreg::io {

struct NpyHeader {
  DType dtype = DType::F64;
  bool big_endian = false;
  bool fortran_order = false;
  std::vector<int64_t> shape;
  size_t header_bytes = 0;  // magic + length field + dict, i.e. offset of the data
  size_t data_bytes() const;
};

// Parses the header from the first bytes of a .npy stream. Throws skyreg::Error (message without a
// path) when the bytes are not a supported .npy header; `available` is how many bytes `p` holds.
NpyHeader parse_npy_header(const uint8_t* p, size_t available);

// Turns raw data bytes (exactly header.data_bytes()) into a C-order host-order array.
NdArray npy_array_from_data(const NpyHeader& h, std::vector<uint8_t> data);

NdArray parse_npy(const uint8_t* p, size_t n);
std::vector<uint8_t> serialize_npy(const NdArray& a, bool fortran_order = false);

NdArray read_npy(const std::string& path);
void write_npy(const std::string& path, const NdArray& a);

}  // namespace skyreg::io
