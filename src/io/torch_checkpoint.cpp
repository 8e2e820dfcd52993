// PyTorch zip checkpoints (torch.save since 1.6): libzip reads the archive, io::pickle the
// `data.pkl` record; tensors are `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, ...)`
// calls whose storage is a persistent id ('storage', torch.FloatStorage, key, location, numel)
// naming the member `<prefix>/data/<key>`.
#include <zip.h>

#include <algorithm>
#include <filesystem>
#include <cstring>

#include "checkpoint_impl.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/memory.hpp"
#include "skyreg/io/pickle.hpp"
#include "zip_util.hpp"

namespace skyreg::io {

namespace {

using pickle::Kind;
using pickle::Value;

// Largest data.pkl we accept: the released MASt3R checkpoint's is ~100 KB.
constexpr uint64_t kMaxPickleBytes = 256u << 20;

DType storage_dtype(const std::string& global) {
  static const std::pair<const char*, DType> kStorages[] = {
      {"torch.FloatStorage", DType::F32}, {"torch.HalfStorage", DType::F16},  {"torch.BFloat16Storage", DType::BF16},
      {"torch.DoubleStorage", DType::F64}, {"torch.LongStorage", DType::I64}, {"torch.IntStorage", DType::I32},
      {"torch.ShortStorage", DType::I16}, {"torch.CharStorage", DType::I8},   {"torch.ByteStorage", DType::U8},
      {"torch.BoolStorage", DType::Bool},
      // _rebuild_tensor_v3's explicit dtypes
      {"torch.float32", DType::F32}, {"torch.float16", DType::F16},  {"torch.bfloat16", DType::BF16},
      {"torch.float64", DType::F64}, {"torch.int64", DType::I64},    {"torch.int32", DType::I32},
      {"torch.int16", DType::I16},   {"torch.int8", DType::I8},      {"torch.uint8", DType::U8},
      {"torch.bool", DType::Bool}};
  for (const auto& [name, t] : kStorages)
    if (global == name) return t;
  throw Error("stored as " + global + ", which skyreg does not read");
}

struct StoredView {
  CheckpointTensor tensor;
  zip_uint64_t member = 0;
  uint64_t storage_elements = 0;
  int64_t offset = 0;
  std::vector<int64_t> stride;
  bool contiguous = true;
};

class ZipArchive {
 public:
  explicit ZipArchive(const std::string& path) {
    zip_ = open_zip_or_fail(path, "not a readable PyTorch checkpoint (zip)");
  }
  ~ZipArchive() { zip_discard(zip_); }
  ZipArchive(const ZipArchive&) = delete;
  ZipArchive& operator=(const ZipArchive&) = delete;
  zip_t* get() const { return zip_; }

  std::vector<std::string> names() const {
    std::vector<std::string> v;
    const zip_int64_t n = zip_get_num_entries(zip_, 0);
    for (zip_int64_t i = 0; i < n; ++i) {
      const char* name = zip_get_name(zip_, zip_uint64_t(i), 0);
      v.push_back(name ? name : "");
    }
    return v;
  }
  bool find(const std::string& name, zip_uint64_t& index) const {
    const zip_int64_t i = zip_name_locate(zip_, name.c_str(), 0);
    if (i < 0) return false;
    index = zip_uint64_t(i);
    return true;
  }
  uint64_t size(zip_uint64_t index) const {
    zip_stat_t st;
    zip_stat_init(&st);
    if (zip_stat_index(zip_, index, 0, &st) != 0 || !(st.valid & ZIP_STAT_SIZE)) throw Error("cannot stat a member");
    return st.size;
  }
  // Bytes [skip, skip + n) of a member into dst.
  void read(zip_uint64_t index, uint64_t skip, uint8_t* dst, uint64_t n, const std::string& what) const {
    zip_file_t* f = zip_fopen_index(zip_, index, 0);
    if (!f) throw Error(what + ": " + zip_strerror(zip_));
    struct Close {
      zip_file_t* f;
      ~Close() { zip_fclose(f); }
    } close{f};
    if (skip && zip_fseek(f, zip_int64_t(skip), SEEK_SET) != 0) {  // compressed members cannot seek: read past
      std::vector<uint8_t> junk(std::min<uint64_t>(skip, 1 << 20));
      for (uint64_t left = skip; left;) {
        const uint64_t k = std::min<uint64_t>(left, junk.size());
        zip_read_exact(f, junk.data(), k, what);
        left -= k;
      }
    }
    zip_read_exact(f, dst, n, what);
  }

 private:
  zip_t* zip_ = nullptr;
};

int64_t int_of(const Value* v, const char* what) {
  if (!v || v->kind != Kind::Int || v->big_integer) throw Error(std::string(what) + " is not an integer");
  return v->integer;
}

std::vector<int64_t> ints_of(const Value* v, const char* what) {
  if (!v || (v->kind != Kind::Tuple && v->kind != Kind::List)) throw Error(std::string(what) + " is not a tuple");
  std::vector<int64_t> out;
  for (const Value* x : v->items) out.push_back(int_of(x, what));
  return out;
}

// The rebuild call behind a tensor value: the function's dotted name and its arguments.
struct RebuildCall {
  std::string function;
  const std::vector<const Value*>* args = nullptr;
};

// Null `args` when the value is no tensor; throws for tensors of kinds skyreg does not read.
RebuildCall tensor_call(const Value* v, int depth = 0) {
  RebuildCall call;
  if (depth > 4 || !v || v->kind != Kind::Object || !v->callable || v->callable->kind != Kind::Global) return call;
  call.function = v->callable->text;
  call.args = &v->items;
  for (int hops = 0; hops < 4; ++hops) {
    const std::string& f = call.function;
    const auto& a = *call.args;
    if (f == "torch._utils._rebuild_tensor_v2" || f == "torch._utils._rebuild_tensor" ||
        f == "torch._utils._rebuild_tensor_v3")
      return call;
    if ((f == "torch._utils._rebuild_parameter" || f == "torch._utils._rebuild_parameter_with_state") &&
        !a.empty()) {
      return tensor_call(a[0], depth + 1);  // nn.Parameter(data, requires_grad, hooks)
    }
    if (f == "torch._tensor._rebuild_from_type_v2" && a.size() >= 3 && a[0]->kind == Kind::Global &&
        a[2]->kind == Kind::Tuple) {
      // (func, subclass, args, state): a tensor subclass, or a tensor with Python attributes
      call.function = a[0]->text;
      call.args = &a[2]->items;
      continue;
    }
    if (f.rfind("torch._utils._rebuild_", 0) == 0 || f.rfind("torch._tensor._rebuild", 0) == 0)
      throw Error("is a " + f.substr(f.rfind('.') + 1) + " tensor, which skyreg does not read");
    break;
  }
  return RebuildCall{};
}

class TorchCheckpoint : public CheckpointReader::Impl {
 public:
  explicit TorchCheckpoint(const std::string& p) : zip_(p) {
    path = p;
    try {
      open();
    } catch (const Error& e) {
      fail(p, e.what());
    }
  }
  const char* format() const override { return "pytorch"; }

  void read_into(const std::string& key, void* dst) const override {
    const StoredView& v = views_.at(key);
    const size_t item = dtype_size(v.tensor.dtype);
    uint8_t* out = static_cast<uint8_t*>(dst);
    const size_t numel = checked_numel(v.tensor.shape, item);
    const std::string what = "tensor '" + key + "'";
    try {
      if (numel == 0) return;
      if (v.contiguous) {
        zip_.read(v.member, uint64_t(v.offset) * item, out, numel * item, what);
      } else {  // a strided view (a transposed weight, a slice of a shared storage): gather it
        check_allocation(v.storage_elements * item, path + ": " + what);
        std::vector<uint8_t> storage(v.storage_elements * item);
        zip_.read(v.member, 0, storage.data(), storage.size(), what);
        std::vector<int64_t> idx(v.tensor.shape.size(), 0);
        for (size_t e = 0; e < numel; ++e) {
          int64_t at = v.offset;
          for (size_t d = 0; d < idx.size(); ++d) at += idx[d] * v.stride[d];
          std::memcpy(out + e * item, storage.data() + size_t(at) * item, item);
          for (size_t d = idx.size(); d-- > 0;) {
            if (++idx[d] < v.tensor.shape[d]) break;
            idx[d] = 0;
          }
        }
      }
    } catch (const Error& e) {
      fail(path, e.what());
    }
    if (big_endian_ && item > 1)
      for (size_t e = 0; e < numel; ++e) std::reverse(out + e * item, out + (e + 1) * item);
  }

 private:
  void open() {
    // The record folder: torch names it after the file ("archive" since 2.x); take the one with data.pkl.
    std::string pkl_name;
    bool torchscript = false;
    for (const std::string& n : zip_.names()) {
      const size_t slash = n.find('/');
      const std::string leaf = slash == std::string::npos ? n : n.substr(slash + 1);
      if (leaf == "constants.pkl") torchscript = true;
      if (pkl_name.empty() && leaf == "data.pkl") {
        pkl_name = n;
        prefix_ = slash == std::string::npos ? "" : n.substr(0, slash + 1);
      }
    }
    if (torchscript && std::filesystem::path(path).filename() == "optimizer.pt")
      throw Error("skyreg train's optimiser state, not weights: the checkpoint's weights are the model.safetensors "
                  "beside it");
    if (torchscript)
      throw Error("a TorchScript archive (torch.jit.save), not a checkpoint; save the model's state_dict() with "
                  "torch.save");
    if (pkl_name.empty()) throw Error("a zip file without data.pkl: not a PyTorch checkpoint");

    zip_uint64_t bo = 0;
    if (zip_.find(prefix_ + "byteorder", bo)) {
      std::string order(std::min<uint64_t>(zip_.size(bo), 16), '\0');
      zip_.read(bo, 0, reinterpret_cast<uint8_t*>(order.data()), order.size(), "byteorder");
      if (order == "big") big_endian_ = true;
      else if (order != "little") throw Error("unknown byteorder '" + order.substr(0, 16) + "'");
    }

    zip_uint64_t pi = 0;
    zip_.find(pkl_name, pi);
    const uint64_t pkl_size = zip_.size(pi);
    if (pkl_size > kMaxPickleBytes) throw Error("data.pkl is " + std::to_string(pkl_size >> 20) + " MB, over the limit");
    std::vector<uint8_t> pkl(pkl_size);
    zip_.read(pi, 0, pkl.data(), pkl.size(), "data.pkl");
    doc_ = pickle::parse(pkl.data(), pkl.size());

    const Value& root = doc_.root();
    if (!root.mapping()) throw Error("data.pkl holds " + pickle::repr(root, 60) + ", not a dict of tensors");
    const Value* state = nullptr;
    for (const char* k : {"model", "state_dict"})
      if (const Value* s = root.get(k); s && has_tensors(*s)) {
        state = s;
        break;
      }
    if (!state && has_tensors(root)) state = &root;
    if (!state) {
      const Value* m = root.get("model");
      if (m && m->kind == Kind::Object && m->callable && m->callable->kind == Kind::Global)
        throw Error("'model' is a pickled " + m->callable->text + " object, not a state dict; save model.state_dict()");
      throw Error("no state dict: neither 'model' nor 'state_dict' nor the checkpoint itself maps names to tensors");
    }
    for (const auto& [k, v] : *state->mapping()) {
      if (!k || !k->is_string()) continue;
      try {
        const RebuildCall call = tensor_call(v);
        if (!call.args) continue;  // not a tensor (a step count, a list): left out
        add_tensor(k->text, call);
      } catch (const Error& e) {
        throw Error("tensor '" + k->text + "' " + e.what());
      }
    }

    metadata["format"] = "pytorch";
    if (const Value* args = root.get("args")) {
      const Value* fields = args->kind == Kind::Object ? args->state : args;  // argparse.Namespace's __dict__
      if (fields && fields->mapping())
        if (const Value* model = fields->get("model"); model && model->is_string()) metadata["model"] = model->text;
    }
    if (const Value* epoch = root.get("epoch"); epoch && epoch->kind == Kind::Int && !epoch->big_integer)
      metadata["epoch"] = std::to_string(epoch->integer);
  }

  static bool has_tensors(const Value& v) {
    const auto* m = v.mapping();
    if (!m) return false;
    for (const auto& kv : *m) {
      try {
        if (tensor_call(kv.second).args) return true;
      } catch (const Error&) {
        return true;  // a tensor of an unsupported kind: still a state dict (its entry is refused by name)
      }
    }
    return false;
  }

  void add_tensor(const std::string& key, const RebuildCall& call) {
    const bool v3 = call.function == "torch._utils._rebuild_tensor_v3";
    const std::vector<const Value*>& a = *call.args;
    if (a.size() < (v3 ? 7u : 4u)) throw Error("has a malformed rebuild call");
    const Value* pid = a[0];
    if (!pid || pid->kind != Kind::PersistentId || !pid->state || pid->state->kind != Kind::Tuple ||
        pid->state->items.size() < 5)
      throw Error("has no storage reference");
    const auto& id = pid->state->items;
    if (!id[0]->is_string() || id[0]->text != "storage" || id[1]->kind != Kind::Global || !id[2]->is_string())
      throw Error("has a malformed storage reference");
    StoredView v;
    v.tensor.dtype = storage_dtype(v3 ? (a[6]->kind == Kind::Global ? a[6]->text : "?") : id[1]->text);
    v.offset = int_of(a[1], "storage offset");
    v.tensor.shape = ints_of(a[2], "size");
    v.stride = ints_of(a[3], "stride");
    if (v.stride.size() != v.tensor.shape.size()) throw Error("has strides of another rank than its size");
    const size_t item = dtype_size(v.tensor.dtype);
    if (!zip_.find(prefix_ + "data/" + id[2]->text, v.member)) throw Error("has no storage data/" + id[2]->text);
    const uint64_t member_bytes = zip_.size(v.member);
    if (member_bytes % item) throw Error("has a storage of " + std::to_string(member_bytes) + " bytes, not whole elements");
    v.storage_elements = member_bytes / item;
    if (v.offset < 0) throw Error("has a negative storage offset");
    for (size_t d = 0; d < v.stride.size(); ++d)
      if (v.tensor.shape[d] < 0 || v.stride[d] < 0) throw Error("has a negative size or stride");
    const size_t numel = checked_numel(v.tensor.shape, item);
    if (numel > 0) {
      // The last element it reaches must lie inside the storage (overflow-checked).
      uint64_t last = uint64_t(v.offset);
      for (size_t d = 0; d < v.stride.size(); ++d) {
        const uint64_t step = uint64_t(v.tensor.shape[d] - 1), s = uint64_t(v.stride[d]);
        if (s && step > (UINT64_MAX - last) / s) throw Error("reaches past any storage");
        last += step * s;
      }
      if (last >= v.storage_elements)
        throw Error("reaches element " + std::to_string(last) + " of a storage of " +
                    std::to_string(v.storage_elements));
      int64_t expect = 1;
      for (size_t d = v.stride.size(); d-- > 0;) {
        if (v.tensor.shape[d] != 1 && v.stride[d] != expect) v.contiguous = false;
        expect *= v.tensor.shape[d];
      }
    }
    if (!tensors.count(key)) keys.push_back(key);
    tensors[key] = v.tensor;
    views_[key] = std::move(v);
  }

  ZipArchive zip_;
  std::string prefix_;
  bool big_endian_ = false;
  pickle::Document doc_;
  std::map<std::string, StoredView> views_;
};

}  // namespace

std::unique_ptr<CheckpointReader::Impl> open_torch_checkpoint(const std::string& path) {
  return std::make_unique<TorchCheckpoint>(path);
}

}  // namespace skyreg::io
