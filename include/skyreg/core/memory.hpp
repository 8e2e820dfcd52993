#pragma once
// Process-wide heap tuning for jobs that allocate the same few large arrays image after image.

#include <cstddef>
#include <cstdint>
#include <string>

namespace skyreg {

// On VMs a first-touch page fault costs ~15 us per 4 KB page, ~60 ms per 16 MB array (measured on
// this project's machines), more than the whole benchmark protocol of an image. So:
//  - arrays up to 32 MB (glibc's maximum threshold) come from the heap, which is never trimmed, and
//    one arena serves all threads (per-thread arenas are unmapped when they empty): later images reuse
//    memory that is already mapped;
//  - the first `reserve_mb` of heap are advised as transparent huge pages (where the kernel offers
//    them), so even the first image takes one fault per 2 MB. The reservation is address space only.
// Call once at the start of main(), before any thread starts.
void tune_heap_for_large_arrays(size_t reserve_mb);

// What one allocation may take: the smaller of the memory the kernel reports available
// (MemAvailable) and the address space left under RLIMIT_AS (`ulimit -v`). Readers call
// check_allocation() before sizing a buffer from a file's claim, so an honest but oversized member
// (a 1000:1 deflate of several GB) is refused with a message instead of dying in the allocator.
uint64_t allocation_budget_bytes();
// Throws skyreg::Error "<what> needs X GB, more than the Y GB this process can allocate" when
// `bytes` exceeds allocation_budget_bytes().
void check_allocation(uint64_t bytes, const std::string& what);

}  // namespace skyreg
