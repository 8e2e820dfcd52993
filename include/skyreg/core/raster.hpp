#pragma once
// A dense row-major 2D grid: the shape of every per-pixel map (lat, lon, depth, masks).
#include <cstddef>
#include <vector>

namespace skyreg {

template <class T>
struct Raster {
  int rows = 0;
  int cols = 0;
  std::vector<T> data;

  Raster() = default;
  Raster(int r, int c, T fill = T()) : rows(r), cols(c), data(static_cast<size_t>(r) * c, fill) {}

  size_t size() const { return data.size(); }
  bool empty() const { return data.empty(); }
  bool same_shape(int r, int c) const { return rows == r && cols == c; }
  template <class U>
  bool same_shape(const Raster<U>& o) const { return rows == o.rows && cols == o.cols; }

  T& operator()(int r, int c) { return data[static_cast<size_t>(r) * cols + c]; }
  const T& operator()(int r, int c) const { return data[static_cast<size_t>(r) * cols + c]; }
  T* ptr() { return data.data(); }
  const T* ptr() const { return data.data(); }
};

}  // namespace skyreg
