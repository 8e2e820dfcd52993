#include "skyreg/core/fs.hpp"

#include <cctype>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "skyreg/core/error.hpp"

namespace fs = std::filesystem;

namespace skyreg {

void write_atomically(const std::string& path, const std::function<void(const std::string&)>& writer) {
  const fs::path target(path);
  if (target.has_parent_path() && !fs::is_directory(target.parent_path()))
    fail(path, "output folder does not exist");
  // The suffix keeps the real extension last so format-sniffing writers (GDAL, OpenCV) still work.
  const std::string tmp = (target.parent_path() / temporary_name(target.filename().string())).string();
  try {
    writer(tmp);
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
  std::error_code ec;
  fs::rename(tmp, target, ec);
  if (ec) {
    const std::string why = ec.message();  // before remove() overwrites ec
    fs::remove(tmp, ec);
    fail(path, "cannot write: " + why);
  }
}

void write_text_atomically(const std::string& path, const std::string& text) {
  write_atomically(path, [&](const std::string& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) fail(path, "cannot open for writing");
    out << text;
    out.flush();
    if (!out) fail(path, "write failed (disk full?)");
  });
}

std::string read_text_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, fs::exists(path) ? "cannot open for reading" : "no such file");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::string> list_files_recursive(const std::string& root, const std::string& suffix) {
  if (!fs::is_directory(root)) fail(root, "not a folder");
  std::vector<fs::path> found;
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(root, fs::directory_options::skip_permission_denied, ec);
       it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (ec) break;
    const auto& p = it->path();
    const std::string name = p.filename().string();
    if (is_temporary_name(name)) {  // a write cut short (SIGKILL), or a staging folder: never an input
      it.disable_recursion_pending();
      continue;
    }
    if (name.size() >= suffix.size() && name.compare(name.size() - suffix.size(), suffix.size(), suffix) == 0 &&
        it->is_regular_file(ec))
      found.push_back(p.lexically_relative(root));  // not fs::relative: it resolves symlinks
  }
  if (ec) fail(root, "cannot list folder: " + ec.message());
  std::sort(found.begin(), found.end(), [](const fs::path& a, const fs::path& b) {
    return std::lexicographical_compare(a.begin(), a.end(), b.begin(), b.end(),
                                        [](const fs::path& x, const fs::path& y) { return x.string() < y.string(); });
  });
  std::vector<std::string> out;
  out.reserve(found.size());
  for (auto& p : found) out.push_back(p.string());
  return out;
}

void ensure_directory(const std::string& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) return;
  // Name the part of the path that is in the way: "a/b/c" where "a/b" is a file says so of "a/b".
  for (fs::path p = fs::path(path); !p.empty() && p != p.root_path(); p = p.parent_path())
    if (fs::exists(fs::symlink_status(p, ec)) && !fs::is_directory(p, ec))
      fail(path, "cannot create folder: " + p.string() + " is a file, not a folder");
  fs::create_directories(path, ec);
  if (ec || !fs::is_directory(path)) fail(path, "cannot create folder: " + (ec ? ec.message() : "not a folder"));
}

void remove_stale_temporaries(const std::string& dir) {
  std::error_code ec;
  for (auto it = fs::directory_iterator(dir, ec); !ec && it != fs::directory_iterator(); it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (!is_temporary_name(name)) continue;
    // ".tmp-<pid>-<name>": the process that wrote it
    const std::string rest = name.substr(std::string(kTemporaryPrefix).size());
    char* end = nullptr;
    const long pid = std::strtol(rest.c_str(), &end, 10);
    if (pid <= 0 || end == rest.c_str() || *end != '-') continue;
    if (::kill(pid_t(pid), 0) == 0 || errno != ESRCH) continue;  // still running (or not ours to judge)
    // Ten minutes untouched too: a process of another host or PID namespace writing into a shared
    // folder looks gone from here, but its temporaries are fresh (a write takes seconds).
    std::error_code rm;
    const auto age = fs::file_time_type::clock::now() - fs::last_write_time(it->path(), rm);
    if (rm || age < std::chrono::minutes(10)) continue;
    fs::remove_all(it->path(), rm);
  }
}

std::string lower_case(std::string s) {
  for (char& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

std::string lower_extension(const std::string& path) { return lower_case(fs::path(path).extension().string()); }

std::string numbered_name(const char* prefix, size_t i) {
  char b[64];
  std::snprintf(b, sizeof b, "%s_%03zu", prefix, i);
  return b;
}

bool is_temporary_name(const std::string& file_name) { return file_name.rfind(kTemporaryPrefix, 0) == 0; }

std::string temporary_name(const std::string& name) {
  return std::string(kTemporaryPrefix) + std::to_string(::getpid()) + "-" + name;
}

bool path_is_directory(const std::string& path) { return fs::is_directory(path); }
bool path_exists(const std::string& path) { return fs::exists(path); }

namespace {
constexpr uint64_t kFnvOffset = 1469598103934665603ull;  // FNV-1a: a fingerprint, not a security hash
uint64_t fnv1a(const char* p, size_t n, uint64_t h) {
  for (size_t i = 0; i < n; ++i) h = (h ^ uint8_t(p[i])) * 1099511628211ull;
  return h;
}
std::string hex16(uint64_t h) {
  char hex[17];
  std::snprintf(hex, sizeof hex, "%016llx", (unsigned long long)h);
  return hex;
}
}  // namespace

FileIdentity file_identity(const std::string& path) {
  std::error_code ec;
  const uint64_t size = std::filesystem::file_size(path, ec);
  if (ec) fail(path, "cannot read: " + ec.message());
  std::ifstream in(path, std::ios::binary);
  const size_t part = size_t(std::min<uint64_t>(size, 1 << 16));
  std::string bytes(2 * part, '\0');
  in.read(bytes.data(), std::streamsize(part));
  in.seekg(std::streamoff(size - part));
  in.read(bytes.data() + part, std::streamsize(part));
  if (!in) fail(path, "cannot read");
  return {size, hex16(fnv1a(bytes.data(), bytes.size(), kFnvOffset))};
}

std::string file_fnv1a(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot read");
  std::vector<char> block(size_t(1) << 20);
  uint64_t h = kFnvOffset;
  while (in) {
    in.read(block.data(), std::streamsize(block.size()));
    h = fnv1a(block.data(), size_t(in.gcount()), h);
  }
  if (in.bad()) fail(path, "cannot read");
  return hex16(h);
}

}  // namespace skyreg
