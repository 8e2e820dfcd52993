#pragma once
// File-system helpers shared by every module: crash-safe writes and reference-style listing.
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace skyreg {

// Writes through `writer(tmp_path)` to a temporary sibling, then renames onto `path`: a reader never
// sees a half-written file, and a killed run leaves at most a stale ".tmp-<pid>-<name>" file behind,
// which every listing below skips.
void write_atomically(const std::string& path, const std::function<void(const std::string& tmp)>& writer);
void write_text_atomically(const std::string& path, const std::string& text);

std::string read_text_file(const std::string& path);

constexpr const char* kTemporaryPrefix = ".tmp-";
bool is_temporary_name(const std::string& file_name);  // a write_atomically temporary (possibly stale)
// ".tmp-<this process's pid>-<name>": the name of this process's temporary for `name`, which
// remove_stale_temporaries can tell from a live process's.
std::string temporary_name(const std::string& name);
// Removes the temporaries in `dir` (files or folders) of processes that are gone, untouched for ten
// minutes: a write cut short by SIGKILL leaves its temporary behind. Those of running processes are kept.
void remove_stale_temporaries(const std::string& dir);

// Every regular file under `root` whose name ends in `suffix`, as paths relative to root, sorted like
// Python's sorted(Path.rglob(...)): component by component, so "a/b.npz" comes before "a-c.npz".
// Temporaries of write_atomically are skipped.
std::vector<std::string> list_files_recursive(const std::string& root, const std::string& suffix);

// Creates `path` and its parents; a skyreg::Error naming it when that is impossible.
void ensure_directory(const std::string& path);
// "prefix_007": the zero-padded names of generated scenes and queries.
std::string numbered_name(const char* prefix, size_t i);
// ASCII lower case (file extensions, band and option names), and a path's extension so (".jpg").
std::string lower_case(std::string s);
std::string lower_extension(const std::string& path);

// A file's size and a hash of its first and last 64 KiB (a LAS header's counts, bounds and date; a
// GeoTIFF's header and tile index; a photo's EXIF and first scans): what tells a changed input from
// the same one, where its path and modification time do not (moved or copied files, `cp -p` of
// another file). FNV-1a: a fingerprint, not a security hash. A skyreg::Error when unreadable.
struct FileIdentity {
  uint64_t bytes = 0;
  std::string fnv1a_ends;  // 16 hex digits
};
FileIdentity file_identity(const std::string& path);
// The same hash over the whole file (16 hex digits): for files small enough to read again (photos),
// where an edit inside a file of the same size must count.
std::string file_fnv1a(const std::string& path);

bool path_is_directory(const std::string& path);
bool path_exists(const std::string& path);

}  // namespace skyreg
