// A caching CPU allocator for libtorch. glibc serves blocks above 32 MB (the largest mmap threshold
// mallopt accepts) with a fresh mmap and unmaps them on free, so every large activation of the
// network (a 16-head 768x768 attention matrix is 38 MB) is faulted in again page by page; page
// faults cost about 15 us per 4 KB page here, which made element-wise ops and batched matmuls 5-10x
// slower than their arithmetic. Large blocks are therefore kept after free and reused for requests
// of the same rounded size, and advised as huge pages. Small blocks go to malloc as before.
#include <c10/core/CPUAllocator.h>
#include <sys/mman.h>

#include <cstdlib>
#include <map>
#include <mutex>
#include <unordered_map>

#include "skyreg/model/runner.hpp"

namespace skyreg::model {

namespace {

constexpr size_t kLarge = 1u << 20;      // from here on blocks are cached
constexpr size_t kRound = 2u << 20;      // large sizes round up to huge-page multiples
constexpr size_t kAlignment = 64;        // as c10's default CPU allocator

class CachingCpuAllocator final : public c10::Allocator {
 public:
  c10::DataPtr allocate(size_t n) const override {
    if (n < kLarge) {
      void* p = nullptr;
      if (posix_memalign(&p, kAlignment, std::max<size_t>(n, 1)) != 0) throw std::bad_alloc();
      return {p, p, &release, c10::Device(c10::DeviceType::CPU)};
    }
    const size_t size = (n + kRound - 1) / kRound * kRound;
    void* p = nullptr;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto it = free_.find(size);
      if (it != free_.end()) {
        p = it->second;
        free_.erase(it);
        cached_bytes_ -= size;
      }
    }
    if (!p) {
      if (posix_memalign(&p, kRound, size) != 0) {
        release_cache();  // out of memory with blocks parked: give them back and retry once
        if (posix_memalign(&p, kRound, size) != 0) throw std::bad_alloc();
      }
      madvise(p, size, MADV_HUGEPAGE);  // fewer faults on first touch; a no-op where THP is off
      std::lock_guard<std::mutex> lock(mutex_);
      sizes_[p] = size;
    }
    return {p, p, &release, c10::Device(c10::DeviceType::CPU)};
  }
  // oneDNN allocates through raw_allocate / raw_deallocate: one deleter for every block.
  c10::DeleterFnPtr raw_deleter() const override { return &release; }

  static CachingCpuAllocator& instance() {
    static CachingCpuAllocator a;
    return a;
  }

 private:
  static void release(void* p) { instance().park(p); }

  void park(void* p) const {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = sizes_.find(p);
    if (it == sizes_.end()) {  // a small block
      std::free(p);
      return;
    }
    const size_t size = it->second;
    if (cached_bytes_ + size > kMaxCached) {  // bound what is kept idle
      sizes_.erase(p);
      std::free(p);
      return;
    }
    free_.emplace(size, p);
    cached_bytes_ += size;
  }
  void release_cache() const {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& [size, p] : free_) {
      sizes_.erase(p);
      std::free(p);
    }
    free_.clear();
    cached_bytes_ = 0;
  }

  static constexpr size_t kMaxCached = size_t(8) << 30;
  mutable std::mutex mutex_;
  mutable std::multimap<size_t, void*> free_;
  mutable std::unordered_map<void*, size_t> sizes_;
  mutable size_t cached_bytes_ = 0;
};

}  // namespace

void install_caching_cpu_allocator() {
  static std::once_flag once;
  std::call_once(once, [] { c10::SetCPUAllocator(&CachingCpuAllocator::instance(), /*priority=*/10); });
}

}  // namespace skyreg::model
