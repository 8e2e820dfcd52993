#include "skyreg/io/safetensors.hpp"

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/memory.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

namespace {
const std::pair<const char*, DType> kDTypes[] = {
    {"BOOL", DType::Bool}, {"I8", DType::I8},   {"I16", DType::I16}, {"I32", DType::I32}, {"I64", DType::I64},
    {"U8", DType::U8},     {"U16", DType::U16}, {"U32", DType::U32}, {"U64", DType::U64}, {"F16", DType::F16},
    {"BF16", DType::BF16}, {"F32", DType::F32}, {"F64", DType::F64}};

DType parse_dtype(const std::string& s) {
  for (const auto& [n, t] : kDTypes)
    if (s == n) return t;
  throw Error("unsupported tensor dtype '" + s + "'");
}

// Largest header we accept: real checkpoints with thousands of tensors stay far below this.
constexpr uint64_t kMaxHeaderBytes = 100u << 20;
}  // namespace

std::string safetensors_dtype_name(DType t) {
  for (const auto& [n, d] : kDTypes)
    if (d == t) return n;
  return "?";
}

SafetensorsReader::SafetensorsReader(const std::string& path) : path_(path) {
  if (!path_exists(path)) fail(path, "no such file");
  std::error_code ec;
  const uint64_t file_size = std::filesystem::file_size(path, ec);
  if (ec) fail(path, "cannot read: " + ec.message());
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot open for reading");
  uint8_t len_bytes[8];
  if (file_size < 8 || !in.read(reinterpret_cast<char*>(len_bytes), 8)) fail(path, "not a safetensors file (too short)");
  uint64_t header_len = 0;
  for (int i = 7; i >= 0; --i) header_len = header_len << 8 | len_bytes[i];
  if (header_len > kMaxHeaderBytes || header_len > file_size - 8)
    fail(path, "not a safetensors file (header length " + std::to_string(header_len) + " exceeds the file)");
  std::string header(header_len, '\0');
  if (!in.read(header.data(), std::streamsize(header_len))) fail(path, "truncated safetensors header");
  data_offset_ = 8 + header_len;
  const uint64_t data_size = file_size - data_offset_;

  nlohmann::json j;
  try {
    j = nlohmann::json::parse(header);
  } catch (const std::exception& e) {
    fail(path, std::string("safetensors header is not valid JSON: ") + e.what());
  }
  if (!j.is_object()) fail(path, "safetensors header is not a JSON object");
  try {
    for (auto it = j.begin(); it != j.end(); ++it) {
      if (it.key() == "__metadata__") {
        if (!it.value().is_object()) throw Error("__metadata__ is not an object");
        for (auto m = it.value().begin(); m != it.value().end(); ++m)
          metadata_[m.key()] = m.value().is_string() ? m.value().get<std::string>() : m.value().dump();
        continue;
      }
      const auto& t = it.value();
      if (!t.is_object() || !t.contains("dtype") || !t.contains("shape") || !t.contains("data_offsets"))
        throw Error("tensor '" + it.key() + "' lacks dtype, shape or data_offsets");
      TensorInfo info;
      info.dtype = parse_dtype(t.at("dtype").get<std::string>());
      for (const auto& d : t.at("shape")) {
        const int64_t v = d.get<int64_t>();
        if (v < 0) throw Error("tensor '" + it.key() + "' has a negative dimension");
        info.shape.push_back(v);
      }
      const auto& off = t.at("data_offsets");
      if (!off.is_array() || off.size() != 2) throw Error("tensor '" + it.key() + "': data_offsets must be [begin, end]");
      info.begin = off[0].get<uint64_t>();
      info.end = off[1].get<uint64_t>();
      const size_t bytes = checked_numel(info.shape, dtype_size(info.dtype)) * dtype_size(info.dtype);
      if (info.begin > info.end || info.end > data_size)
        throw Error("tensor '" + it.key() + "' data_offsets [" + std::to_string(info.begin) + ", " +
                    std::to_string(info.end) + "] lie past the end of the file (data section " +
                    std::to_string(data_size) + " bytes)");
      if (info.end - info.begin != bytes)
        throw Error("tensor '" + it.key() + "' needs " + std::to_string(bytes) + " bytes but data_offsets span " +
                    std::to_string(info.end - info.begin));
      keys_.push_back(it.key());
      tensors_.emplace(it.key(), std::move(info));
    }
  } catch (const Error& e) {
    fail(path, e.what());
  } catch (const std::exception& e) {
    fail(path, std::string("malformed safetensors header: ") + e.what());
  }
  // nlohmann::json sorts object keys; restore file order by data offset, which writers follow.
  std::stable_sort(keys_.begin(), keys_.end(),
                   [&](const std::string& a, const std::string& b) { return tensors_[a].begin < tensors_[b].begin; });
}

const TensorInfo& SafetensorsReader::info(const std::string& key) const {
  auto it = tensors_.find(key);
  if (it == tensors_.end()) fail(path_, "missing tensor '" + key + "'");
  return it->second;
}

NdArray SafetensorsReader::read(const std::string& key) const {
  const TensorInfo& t = info(key);
  NdArray a;
  a.dtype = t.dtype;
  a.shape = t.shape;
  check_allocation(t.end - t.begin, path_ + ": tensor '" + key + "'");
  a.bytes.resize(size_t(t.end - t.begin));
  std::ifstream in(path_, std::ios::binary);
  in.seekg(std::streamoff(data_offset_ + t.begin));
  if (!in.read(reinterpret_cast<char*>(a.bytes.data()), std::streamsize(a.bytes.size())))
    fail(path_, "tensor '" + key + "' is truncated");
  return a;
}

void write_safetensors(const std::string& path, const std::vector<std::pair<std::string, NdArray>>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  std::vector<TensorSpec> specs;
  for (const auto& [name, a] : tensors) {
    if (a.bytes.size() != checked_numel(a.shape, dtype_size(a.dtype)) * dtype_size(a.dtype))
      fail(path, "tensor '" + name + "' holds " + std::to_string(a.bytes.size()) + " bytes, not its shape's");
    specs.push_back({name, a.dtype, a.shape});
  }
  write_safetensors_streamed(path, specs, metadata, [&](size_t i, uint8_t* dst) {
    const NdArray& a = tensors[i].second;
    std::copy(a.bytes.begin(), a.bytes.end(), dst);
  });
}

void write_safetensors_streamed(const std::string& path, const std::vector<TensorSpec>& specs,
                                const std::map<std::string, std::string>& metadata,
                                const std::function<void(size_t, uint8_t*)>& fill) {
  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  uint64_t offset = 0;
  std::vector<size_t> sizes;
  for (const TensorSpec& t : specs) {
    if (t.name == "__metadata__") fail(path, "'__metadata__' is not a valid tensor name");
    sizes.push_back(checked_numel(t.shape, dtype_size(t.dtype)) * dtype_size(t.dtype));
    header[t.name] = {{"dtype", safetensors_dtype_name(t.dtype)}, {"shape", t.shape},
                      {"data_offsets", {offset, offset + sizes.back()}}};
    offset += sizes.back();
  }
  std::string h = header.dump();
  h.append((8 - h.size() % 8) % 8, ' ');  // align the data section to 8 bytes, as the reference writer does
  write_atomically(path, [&](const std::string& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) fail(path, "cannot open for writing");
    char len[8];
    for (int i = 0; i < 8; ++i) len[i] = char((uint64_t(h.size()) >> (8 * i)) & 0xff);
    out.write(len, 8);
    out.write(h.data(), std::streamsize(h.size()));
    std::vector<uint8_t> buf;
    for (size_t i = 0; i < specs.size(); ++i) {
      check_allocation(sizes[i], path + ": tensor '" + specs[i].name + "'");
      buf.assign(sizes[i], 0);
      fill(i, buf.data());
      out.write(reinterpret_cast<const char*>(buf.data()), std::streamsize(buf.size()));
    }
    out.flush();
    if (!out) fail(path, "write failed (disk full?)");
  });
}

}  // namespace skyreg::io
