#pragma once
// Minimal fork-join parallelism over an index range (std::thread; no pool needed for our coarse tasks).
#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <system_error>
#include <thread>
#include <vector>

namespace skyreg {

inline int default_thread_count() { return std::max(1u, std::thread::hardware_concurrency()); }

// Calls fn(begin, end) on contiguous chunks of [0, n) from `threads` threads. The first exception
// thrown by any chunk is re-thrown in the caller after all threads joined.
template <class Fn>
void parallel_for_chunks(size_t n, int threads, Fn&& fn) {
  threads = std::max(1, std::min<int>(threads, int(n / 4096) + 1));
  if (threads == 1) { fn(size_t(0), n); return; }
  std::vector<std::thread> pool;
  std::exception_ptr error;
  std::mutex error_mutex;
  const size_t chunk = (n + threads - 1) / threads;
  for (int t = 0; t < threads; ++t) {
    const size_t b = t * chunk, e = std::min(n, b + chunk);
    if (b >= e) break;
    auto run = [&, b, e] {
      try { fn(b, e); } catch (...) { std::lock_guard<std::mutex> l(error_mutex); if (!error) error = std::current_exception(); }
    };
    try {
      pool.emplace_back(run);
    } catch (const std::system_error&) {
      run();  // could not start a thread: do this chunk here
    }
  }
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

// Calls fn(i) for every i in [0, n), handing out indices one at a time (for coarse work items like files).
template <class Fn>
void parallel_for_each_index(size_t n, int threads, Fn&& fn) {
  threads = std::max(1, std::min<int>(threads, int(n)));
  std::atomic<size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&] {
    for (size_t i; (i = next.fetch_add(1)) < n;) {
      try { fn(i); } catch (...) { std::lock_guard<std::mutex> l(error_mutex); if (!error) error = std::current_exception(); }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) {
    try {
      pool.emplace_back(worker);
    } catch (const std::system_error&) {
      break;  // no more threads to be had: the ones started (and this one) share the work
    }
  }
  worker();
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace skyreg
