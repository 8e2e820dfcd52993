#pragma once
// Helpers shared by the test suites.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include <filesystem>
#include <functional>
#include <string>

#include "skyreg/core/error.hpp"

namespace skyreg::test {

// A per-process scratch folder under the system temp dir: temp_path("suite", "x.npz").
inline std::string temp_path(const std::string& suite, const std::string& name) {
  const std::filesystem::path d =
      std::filesystem::temp_directory_path() / ("skyreg_test_" + suite + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  return (d / name).string();
}

// The message of the skyreg::Error that f throws, or "" when it throws none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const skyreg::Error& e) {
    return e.what();
  }
  return "";
}

// Runs `command` (through /bin/sh, output discarded), waits until `ready()` holds, then SIGKILLs it,
// as a user's Ctrl-\ or a scheduler's pre-emption would. False when it finished before the kill.
inline bool kill_when(const std::string& command, const std::function<bool()>& ready) {
  const pid_t pid = fork();
  if (pid == 0) {
    const int null = ::open("/dev/null", O_WRONLY);
    dup2(null, 1);
    dup2(null, 2);
    execl("/bin/sh", "sh", "-c", ("exec " + command).c_str(), static_cast<char*>(nullptr));
    _exit(127);
  }
  for (int i = 0; i < 12000 && !ready(); ++i) {
    int status = 0;
    if (waitpid(pid, &status, WNOHANG) == pid) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFSIGNALED(status);
}

}  // namespace skyreg::test
