#pragma once
// Each subcommand registers its options on the CLI11 app and, when selected, stores the function
// that runs it in `run` (so errors are handled in one place, main.cpp).
#include <functional>
#include <string>

#include <CLI/CLI.hpp>

namespace skyreg::app {

using Runner = std::function<int()>;

// "--size WxH" (throws skyreg::Error otherwise).
// "WxH" -> width, height; the error names `option`.
void parse_size(const std::string& text, int& width, int& height, const std::string& option = "--size");

void add_gps_command(CLI::App& app, Runner& run);
void add_eval_command(CLI::App& app, Runner& run);
void add_eval_merge_command(CLI::App& app, Runner& run);
void add_info_command(CLI::App& app, Runner& run);
void add_synth_command(CLI::App& app, Runner& run);
void add_intrinsics_command(CLI::App& app, Runner& run);
void add_register_command(CLI::App& app, Runner& run);
void add_bench_command(CLI::App& app, Runner& run);
void add_build_command(CLI::App& app, Runner& run);
void add_model_command(CLI::App& app, Runner& run);  // built with libtorch only
void add_train_command(CLI::App& app, Runner& run);  // built with libtorch only

}  // namespace skyreg::app
