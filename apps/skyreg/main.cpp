// skyreg: pixel-wise geo-registration of drone images. One binary, one subcommand per task.
#include <algorithm>
#include <cstdio>
#include <exception>
#include <thread>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/memory.hpp"
#ifdef SKYREG_WITH_TORCH
#include "skyreg/model/plugin_loader.hpp"
#endif

int main(int argc, char** argv) {
  // Folder jobs allocate the same large arrays for every image: keep them mapped (core/memory.hpp).
  skyreg::tune_heap_for_large_arrays(std::min<size_t>(4096, 192 * std::max(1u, std::thread::hardware_concurrency())));
  CLI::App app{"skyreg: pixel-wise geo-registration of drone images against satellite references"};
  app.require_subcommand(1);
  app.set_version_flag("--version", [] {
    std::string v = "skyreg " SKYREG_VERSION;
#ifdef SKYREG_WITH_TORCH
    // Which plugin and weights an installed or moved skyreg uses (this opens libtorch: 0.6 s).
    bool found = false;
    const std::string plugin = skyreg::model::torch_plugin_location(&found);
    v += "\nnetwork plugin: " + (found ? plugin : "none (" + plugin + ")");
    if (found) v += "\nlearned-feature weights: " + skyreg::model::torch_plugin().models_dir();
#else
    v += "\nnetwork plugin: none (built without libtorch)";
#endif
    return v;
  });
  skyreg::app::Runner run;
  skyreg::app::add_gps_command(app, run);
  skyreg::app::add_eval_command(app, run);
  skyreg::app::add_eval_merge_command(app, run);
  skyreg::app::add_info_command(app, run);
  skyreg::app::add_synth_command(app, run);
  skyreg::app::add_intrinsics_command(app, run);
  skyreg::app::add_register_command(app, run);
  skyreg::app::add_bench_command(app, run);
  skyreg::app::add_build_command(app, run);
#ifdef SKYREG_WITH_TORCH
  skyreg::app::add_model_command(app, run);
  skyreg::app::add_train_command(app, run);
  skyreg::model::use_torch_plugin("");  // libtorch opens only when a network is used
#endif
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
