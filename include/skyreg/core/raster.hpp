#pragma once
// A dense row-major 2D grid: the shape of every per-pixel map (lat, lon, depth, masks).
#include <cstddef>
#include <memory>
#include <new>
#include <utility>
#include <vector>

namespace skyreg {

// std::allocator, except that resize() leaves new trivially-constructible elements uninitialised
// instead of zeroing them: rasters are always written right after they are sized, and zeroing
// 16 MB arrays that are overwritten at once cost ~8 ms per evaluated image.
template <class T>
struct DefaultInitAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = DefaultInitAllocator<U>;
  };
  DefaultInitAllocator() = default;
  template <class U>
  DefaultInitAllocator(const DefaultInitAllocator<U>&) noexcept {}
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible<U>::value) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};

template <class T>
using Buffer = std::vector<T, DefaultInitAllocator<T>>;

template <class T>
struct Raster {
  int rows = 0;
  int cols = 0;
  Buffer<T> data;  // explicit fills (the constructor's `fill`) still initialise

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
