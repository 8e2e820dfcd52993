#pragma once
// Helpers shared by the test suites.
#include <fcntl.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <set>
#include <thread>

#include <filesystem>
#include <fstream>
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

// Little-endian fields patched into a file's bytes (hostile-file tests).
inline void put_u16(std::string& b, size_t at, uint16_t v) {
  b[at] = char(v & 0xff);
  b[at + 1] = char(v >> 8);
}
inline void put_u32(std::string& b, size_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) b[at + size_t(i)] = char((v >> (8 * i)) & 0xff);
}
inline void put_u64(std::string& b, size_t at, uint64_t v) {
  for (int i = 0; i < 8; ++i) b[at + size_t(i)] = char((v >> (8 * i)) & 0xff);
}

inline size_t vm_size_bytes() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmSize:", 0) == 0) return size_t(std::stoull(line.substr(7))) * 1024;
  return 0;
}

// Runs f in a forked child whose address space may grow by only `headroom` bytes; returns the
// skyreg::Error message f throws there, or what went wrong instead ("no error", "bad_alloc", a signal).
inline std::string error_under_memory_limit(const std::function<void()>& f, size_t headroom = 200u << 20) {
  int fds[2];
  if (pipe(fds) != 0) return "pipe failed";
  const pid_t pid = fork();
  if (pid == 0) {
    close(fds[0]);
    rlimit rl{};
    rl.rlim_cur = rl.rlim_max = vm_size_bytes() + headroom;
    setrlimit(RLIMIT_AS, &rl);
    std::string msg;
    try {
      f();
      msg = "no error";
    } catch (const skyreg::Error& e) {
      msg = std::string("Error: ") + e.what();
    } catch (const std::bad_alloc&) {
      msg = "bad_alloc";
    } catch (...) {
      msg = "another exception";
    }
    (void)!write(fds[1], msg.data(), msg.size());
    _exit(0);
  }
  close(fds[1]);
  std::string msg;
  char buf[512];
  for (ssize_t k; (k = read(fds[0], buf, sizeof buf)) > 0;) msg.append(buf, size_t(k));
  close(fds[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  if (WIFSIGNALED(status)) return "killed by signal " + std::to_string(WTERMSIG(status));
  return msg;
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
