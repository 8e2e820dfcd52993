#include "skyreg/core/progress.hpp"

#include <unistd.h>

#include <cstdio>

namespace skyreg {

namespace {
std::string format_duration(double s) {
  char buf[32];
  if (s < 60) std::snprintf(buf, sizeof buf, "%.0fs", s);
  else if (s < 3600) std::snprintf(buf, sizeof buf, "%dm%02ds", int(s) / 60, int(s) % 60);
  else std::snprintf(buf, sizeof buf, "%dh%02dm", int(s) / 3600, (int(s) % 3600) / 60);
  return buf;
}
}  // namespace

Progress::Progress(std::string label, size_t total, bool enabled, double log_every_s)
    : label_(std::move(label)), total_(total), enabled_(enabled && total > 0), tty_(::isatty(2) != 0),
      log_every_s_(log_every_s), start_(std::chrono::steady_clock::now()), last_draw_(start_) {}

Progress::~Progress() { finish(); }

void Progress::advance(size_t n, const std::string& note) {
  std::lock_guard<std::mutex> lock(mutex_);
  done_ += n;
  if (!note.empty()) note_ = note;
  if (!enabled_ || finished_) return;
  const auto now = std::chrono::steady_clock::now();
  const double since = std::chrono::duration<double>(now - last_draw_).count();
  // The final state is drawn by finish(), once.
  if (done_ < total_ && ((tty_ && since > 0.1) || (!tty_ && since > log_every_s_))) {
    last_draw_ = now;
    draw(false);
  }
}

void Progress::finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (!enabled_ || finished_) return;
  finished_ = true;
  draw(true);
}

void Progress::draw(bool final_line) {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = elapsed > 0 ? done_ / elapsed : 0.0;
  const double eta = rate > 0 && total_ > done_ ? (total_ - done_) / rate : 0.0;
  const int width = 28;
  const int filled = total_ ? int(double(done_) / total_ * width) : width;
  std::string bar(size_t(filled), '=');
  bar.resize(width, ' ');
  char buf[512];
  std::snprintf(buf, sizeof buf, "%s [%s] %zu/%zu  %.1f/s  %s %s  %s", label_.c_str(), bar.c_str(), done_, total_,
                rate, final_line ? "took" : "eta", format_duration(final_line ? elapsed : eta).c_str(),
                note_.c_str());
  if (tty_) std::fprintf(stderr, "\r\033[K%s%s", buf, final_line ? "\n" : "");
  else std::fprintf(stderr, "%s\n", buf);
  std::fflush(stderr);
}

}  // namespace skyreg
