#pragma once
// Helpers shared by the test suites.
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <set>
#include <thread>

#include <filesystem>
#include <functional>
#include <string>

#include "skyreg/core/error.hpp"

namespace skyreg::test {

// The scratch folders a test process made, removed when it exits, so that test runs leave nothing
// in the temp dir (they used to: 62 GB after a few hundred runs on one machine). Set
// SKYREG_KEEP_TEST_FILES=1 to keep them for a look. Forked children leave with _exit and remove
// nothing.
class ScratchFolders {
 public:
  ScratchFolders() = default;
  ScratchFolders(const ScratchFolders&) = delete;
  ScratchFolders& operator=(const ScratchFolders&) = delete;
  ~ScratchFolders() {
    if (std::getenv("SKYREG_KEEP_TEST_FILES")) return;
    for (const auto& d : dirs_) {
      std::error_code ec;
      std::filesystem::remove_all(d, ec);
    }
  }
  void add(const std::filesystem::path& d) { dirs_.insert(d); }

 private:
  std::set<std::filesystem::path> dirs_;
};
inline ScratchFolders& scratch_folders() {
  static ScratchFolders folders;
  return folders;
}

// This process's scratch folder `prefix`_PID under the system temp dir (created; removed at exit).
inline std::filesystem::path scratch_dir(const std::string& prefix) {
  const std::filesystem::path d = std::filesystem::temp_directory_path() / (prefix + "_" + std::to_string(::getpid()));
  std::filesystem::create_directories(d);
  scratch_folders().add(d);
  return d;
}

// A path in this process's scratch folder of a suite: temp_path("suite", "x.npz").
inline std::string temp_path(const std::string& suite, const std::string& name) {
  return (scratch_dir("skyreg_test_" + suite) / name).string();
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
