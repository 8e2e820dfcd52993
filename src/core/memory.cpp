#include "skyreg/core/memory.hpp"

#include <malloc.h>
#include <sys/mman.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <vector>

namespace skyreg {

void tune_heap_for_large_arrays(size_t reserve_mb) {
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_ARENA_MAX, 1);
  // Grow the heap by reserve_mb in blocks below the mmap threshold (so they come from brk), advise the
  // range, and free the blocks: the heap keeps the range (no trimming) and the advice stays on it.
  constexpr size_t kBlock = 16u << 20, kHuge = 2u << 20;
  std::vector<void*> blocks;
  for (size_t mb = 0; mb < reserve_mb; mb += kBlock >> 20) {
    void* b = std::malloc(kBlock);
    if (!b) break;
    blocks.push_back(b);
  }
  if (blocks.empty()) return;
  uintptr_t lo = UINTPTR_MAX, hi = 0;
  for (void* b : blocks) {
    lo = std::min(lo, uintptr_t(b));
    hi = std::max(hi, uintptr_t(b) + kBlock);
  }
  lo = (lo + kHuge - 1) & ~uintptr_t(kHuge - 1);
  hi &= ~uintptr_t(kHuge - 1);
  if (hi > lo) madvise(reinterpret_cast<void*>(lo), hi - lo, MADV_HUGEPAGE);  // a no-op where THP is off
  for (void* b : blocks) std::free(b);
}

}  // namespace skyreg
