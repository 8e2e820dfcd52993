#include "skyreg/core/memory.hpp"

#include <malloc.h>
#include <sys/mman.h>
#include <sys/resource.h>

#include <algorithm>
#include <cstdint>
#include <cstdlib>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "skyreg/core/error.hpp"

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

namespace {
// A /proc file's "Key: N kB" line (Linux), in bytes; 0 when absent.
uint64_t proc_kb(const char* file, const char* key) {
  std::ifstream in(file);
  const std::string k = std::string(key) + ":";
  for (std::string line; std::getline(in, line);)
    if (line.rfind(k, 0) == 0) return uint64_t(std::strtoull(line.c_str() + k.size(), nullptr, 10)) * 1024;
  return 0;
}
}  // namespace

uint64_t allocation_budget_bytes() {
  uint64_t budget = proc_kb("/proc/meminfo", "MemAvailable");
  if (budget == 0) budget = UINT64_MAX;  // not Linux: no figure to go by
  rlimit r{};
  if (getrlimit(RLIMIT_AS, &r) == 0 && r.rlim_cur != RLIM_INFINITY) {
    const uint64_t used = proc_kb("/proc/self/status", "VmSize");
    budget = std::min<uint64_t>(budget, r.rlim_cur > used ? r.rlim_cur - used : 0);
  }
  return budget;
}

void check_allocation(uint64_t bytes, const std::string& what) {
  if (bytes < (64u << 20)) return;  // small buffers: not worth two /proc reads
  const uint64_t budget = allocation_budget_bytes();
  if (bytes <= budget) return;
  char msg[160];
  std::snprintf(msg, sizeof msg, " needs %.2f GB, more than the %.2f GB this process can allocate (memory or ulimit -v)",
                bytes / 1e9, budget / 1e9);
  fail(what + msg);
}

}  // namespace skyreg
