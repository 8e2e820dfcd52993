#pragma once
// The skyreg binary as a user runs it: a shell command's exit code, stdout and stderr, and the
// "one clear error line" every bad input must give.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>

namespace skyreg::test {

struct CliResult {
  int code;
  std::string out, err;
};

// Runs a shell command line; stderr goes through `err_file`.
inline CliResult run_shell(const std::string& cmd, const std::string& err_file) {
  FILE* p = popen((cmd + " 2>" + err_file).c_str(), "r");
  CliResult r{-1, "", ""};
  char buf[4096];
  for (size_t n; (n = fread(buf, 1, sizeof buf, p)) > 0;) r.out.append(buf, n);
  const int status = pclose(p);
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream e(err_file);
  r.err.assign(std::istreambuf_iterator<char>(e), {});
  return r;
}

// Exit code 1 and exactly one line on stderr, starting "skyreg: error:" and naming `needle`.
inline void expect_one_error_line(const CliResult& r, const std::string& needle) {
  SCOPED_TRACE("expecting an error with '" + needle + "'");
  EXPECT_EQ(r.code, 1) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_EQ(r.err.rfind("skyreg: error:", 0), 0u) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
}

}  // namespace skyreg::test
