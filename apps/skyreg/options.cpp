// Option values several subcommands share.
#include <cstdio>

#include "commands.hpp"
#include "skyreg/core/error.hpp"

namespace skyreg::app {

void parse_size(const std::string& text, int& width, int& height, const std::string& option) {
  int w = 0, h = 0;
  char x = 0, extra = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &extra) != 3 || (x != 'x' && x != 'X'))
    fail(option + " must look like WIDTHxHEIGHT (e.g. 512x384), got '" + text + "'");
  width = w;
  height = h;
}

}  // namespace skyreg::app
