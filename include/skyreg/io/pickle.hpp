#pragma once
// A bounded reader of Python pickles (every opcode of protocols 0-5 that plain data uses). It builds a
// tree of values and never executes anything: a global (module + name) stays a name, and calling it
// (REDUCE, NEWOBJ, OBJ, INST) gives an Object that records the callable, its arguments and any BUILD
// state, so the caller decides what `torch._utils._rebuild_tensor_v2(...)` or
// `argparse.Namespace(...)` means. Persistent ids (how torch.save refers to storages) stay opaque.
// Written here because no Debian C/C++ library reads pickles without an embedded Python.
#include <cstddef>
#include <cstdint>
#include <deque>
#include <string>
#include <utility>
#include <vector>

namespace skyreg::io::pickle {

enum class Kind { None, Bool, Int, Float, String, Bytes, List, Tuple, Dict, Set, Global, Object, PersistentId };

struct Value {
  Kind kind = Kind::None;
  bool boolean = false;
  int64_t integer = 0;
  bool big_integer = false;  // an int beyond 64 bits (its value is not kept)
  double real = 0;
  std::string text;                                    // String, Bytes; Global: "module.name"
  std::vector<const Value*> items;                     // List, Tuple, Set; Object: the call's arguments
  std::vector<std::pair<const Value*, const Value*>> entries;  // Dict; Object: items set on it
  std::vector<const Value*> elements;                  // Object: values appended to it
  const Value* callable = nullptr;                     // Object: the Global it was made by
  const Value* state = nullptr;                        // Object: BUILD's argument; PersistentId: the id

  bool is_string() const { return kind == Kind::String; }
  bool is_global(const char* dotted) const { return kind == Kind::Global && text == dotted; }
  // Object made by the global `dotted` (e.g. "collections.OrderedDict").
  bool made_by(const char* dotted) const { return kind == Kind::Object && callable && callable->is_global(dotted); }
  // The entries of a Dict, or of an Object used as a mapping (OrderedDict, defaultdict, ...); null otherwise.
  const std::vector<std::pair<const Value*, const Value*>>* mapping() const;
  // Value of the string key `key` in mapping(), or null.
  const Value* get(const std::string& key) const;
};

struct Limits {
  size_t max_values = 4'000'000;  // every value made, containers included
  size_t max_depth = 10'000;      // nesting of MARKs
};

// The values of one pickle; pointers stay valid while the Document lives.
class Document {
 public:
  const Value& root() const { return *root_; }

 private:
  friend Document parse(const uint8_t*, size_t, const Limits&);
  std::deque<Value> arena_;
  const Value* root_ = nullptr;
};

// Throws skyreg::Error (with the byte offset) on anything malformed, truncated or over the limits,
// and on what a data file never needs: extension codes and out-of-band buffers.
Document parse(const uint8_t* data, size_t size, const Limits& limits = {});

// A short Python-like rendering for messages and metadata (depth- and length-bounded).
std::string repr(const Value& v, size_t max_chars = 200);

}  // namespace skyreg::io::pickle
