#pragma once
// A thread-safe progress bar on stderr for long jobs. On a terminal it redraws one line; otherwise
// (logs, CI) it prints a plain line at most every `log_every_s` seconds, so logs stay short.
#include <chrono>
#include <cstddef>
#include <mutex>
#include <string>

namespace skyreg {

class Progress {
 public:
  Progress(std::string label, size_t total, bool enabled = true, double log_every_s = 10.0);
  ~Progress();
  void advance(size_t n = 1, const std::string& note = "");
  void finish();

 private:
  void draw(bool final_line);
  std::string label_;
  size_t total_;
  size_t done_ = 0;
  bool enabled_;
  bool tty_;
  bool finished_ = false;
  double log_every_s_;
  std::string note_;
  std::chrono::steady_clock::time_point start_, last_draw_;
  std::mutex mutex_;
};

}  // namespace skyreg
