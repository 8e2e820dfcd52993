// skyreg: pixel-wise geo-registration of drone images. One binary, one subcommand per task.
#include <malloc.h>

#include <cstdio>
#include <exception>

#include "commands.hpp"
#include "skyreg/core/error.hpp"

int main(int argc, char** argv) {
  // Keep freed memory in the heap for the next image instead of returning it to the kernel: on VMs
  // first-touch page faults cost ~15 us per page, i.e. ~60 ms per 16 MB array (measured here), which
  // was more than the whole protocol. So: arrays up to 32 MB (glibc's maximum) come from the heap,
  // the heap is never trimmed, and one arena serves all threads (per-thread arenas are unmapped when
  // they empty, which put the faults back for every image). Folder jobs then reuse the same buffers.
  mallopt(M_MMAP_THRESHOLD, 32 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_ARENA_MAX, 1);
  CLI::App app{"skyreg: pixel-wise geo-registration of drone images against satellite references"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "skyreg 0.1.0");
  skyreg::app::Runner run;
  skyreg::app::add_gps_command(app, run);
  skyreg::app::add_eval_command(app, run);
  skyreg::app::add_eval_merge_command(app, run);
  skyreg::app::add_info_command(app, run);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  try {
    return run ? run() : 0;
  } catch (const skyreg::Error& e) {
    std::fprintf(stderr, "skyreg: error: %s\n", e.what());
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "skyreg: error: out of memory\n");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "skyreg: error: %s\n", e.what());
  }
  return 1;
}
