#include "skyreg/io/pickle.hpp"

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <unordered_map>

#include "skyreg/core/error.hpp"

namespace skyreg::io::pickle {

const std::vector<std::pair<const Value*, const Value*>>* Value::mapping() const {
  return kind == Kind::Dict || kind == Kind::Object ? &entries : nullptr;
}

const Value* Value::get(const std::string& key) const {
  const auto* m = mapping();
  if (!m) return nullptr;
  for (auto it = m->rbegin(); it != m->rend(); ++it)  // the last SETITEM of a key wins, as in Python
    if (it->first && it->first->is_string() && it->first->text == key) return it->second;
  return nullptr;
}

namespace {

class Parser {
 public:
  Parser(const uint8_t* d, size_t n, const Limits& lim, std::deque<Value>& arena)
      : d_(d), n_(n), lim_(lim), arena_(arena) {}

  const Value* run() {
    while (true) {
      const size_t at = pos_;
      const uint8_t op = u8();
      op_at_ = at;
      if (step(op)) return pop();
    }
  }

 private:
  [[noreturn]] void bad(const std::string& what) const {
    throw Error("pickle: " + what + " at byte " + std::to_string(op_at_));
  }
  void need(size_t k) const {
    if (k > n_ - pos_) bad("truncated data");
  }
  uint8_t u8() {
    need(1);
    return d_[pos_++];
  }
  uint64_t le(size_t bytes) {
    need(bytes);
    uint64_t v = 0;
    for (size_t i = 0; i < bytes; ++i) v |= uint64_t(d_[pos_ + i]) << (8 * i);
    pos_ += bytes;
    return v;
  }
  std::string take(uint64_t len) {
    if (len > n_ - pos_) bad("a length of " + std::to_string(len) + " bytes past the end");
    std::string s(reinterpret_cast<const char*>(d_ + pos_), size_t(len));
    pos_ += size_t(len);
    return s;
  }
  std::string line() {
    const void* nl = std::memchr(d_ + pos_, '\n', n_ - pos_);
    if (!nl) bad("unterminated text argument");
    const size_t len = size_t(static_cast<const uint8_t*>(nl) - (d_ + pos_));
    std::string s = take(len);
    ++pos_;
    return s;
  }

  Value* make(Kind k) {
    if (arena_.size() >= lim_.max_values) bad("more than " + std::to_string(lim_.max_values) + " values");
    arena_.emplace_back();
    arena_.back().kind = k;
    return &arena_.back();
  }
  Value* push(Value* v) {
    stack_.push_back(v);
    return v;
  }
  Value* pop() {
    if (stack_.size() <= (marks_.empty() ? 0 : marks_.back())) bad("pop from an empty stack");
    Value* v = stack_.back();
    stack_.pop_back();
    return v;
  }
  Value* top() {
    if (stack_.size() <= (marks_.empty() ? 0 : marks_.back())) bad("empty stack");
    return stack_.back();
  }
  std::vector<const Value*> pop_mark() {
    if (marks_.empty()) bad("no MARK on the stack");
    const size_t k = marks_.back();
    marks_.pop_back();
    std::vector<const Value*> items(stack_.begin() + std::ptrdiff_t(k), stack_.end());
    stack_.resize(k);
    return items;
  }

  Value* integer_value(int64_t v) {
    Value* x = make(Kind::Int);
    x->integer = v;
    return x;
  }
  // Two's-complement little-endian bytes (LONG1 / LONG4).
  Value* long_value(const std::string& bytes) {
    Value* x = make(Kind::Int);
    if (bytes.size() > 8) {
      x->big_integer = true;
      return x;
    }
    uint64_t u = 0;
    for (size_t i = 0; i < bytes.size(); ++i) u |= uint64_t(uint8_t(bytes[i])) << (8 * i);
    if (!bytes.empty() && bytes.size() < 8 && (uint8_t(bytes.back()) & 0x80)) u |= ~uint64_t(0) << (8 * bytes.size());
    x->integer = int64_t(u);
    return x;
  }
  Value* decimal_value(std::string s) {
    if (!s.empty() && s.back() == 'L') s.pop_back();
    if (s.empty()) bad("empty integer");
    errno = 0;
    char* end = nullptr;
    const long long v = std::strtoll(s.c_str(), &end, 10);
    if (*end != '\0') bad("malformed integer '" + s.substr(0, 40) + "'");
    Value* x = make(Kind::Int);
    if (errno == ERANGE) x->big_integer = true;
    else x->integer = v;
    return x;
  }
  Value* string_value(Kind k, std::string s) {
    Value* x = make(k);
    x->text = std::move(s);
    return x;
  }
  // Protocol 0's STRING argument: a Python repr, quoted, with backslash escapes.
  std::string unquote(const std::string& s) {
    if (s.size() < 2 || (s[0] != '\'' && s[0] != '"') || s.back() != s[0]) bad("malformed quoted string");
    std::string out;
    for (size_t i = 1; i + 1 < s.size(); ++i) {
      if (s[i] != '\\' || i + 2 >= s.size()) {
        out += s[i];
        continue;
      }
      const char e = s[++i];
      switch (e) {
        case 'n': out += '\n'; break;
        case 't': out += '\t'; break;
        case 'r': out += '\r'; break;
        case 'x':
          if (i + 2 >= s.size()) bad("malformed \\x escape");
          out += char(std::strtol(s.substr(i + 1, 2).c_str(), nullptr, 16));
          i += 2;
          break;
        default: out += e;
      }
    }
    return out;
  }
  Value* object(const Value* callable, std::vector<const Value*> args) {
    Value* o = make(Kind::Object);
    o->callable = callable;
    o->items = std::move(args);
    return o;
  }
  static const std::vector<const Value*>& tuple_items(const Value* v, Parser* p, const char* what) {
    if (v->kind != Kind::Tuple) p->bad(std::string(what) + " arguments are not a tuple");
    return v->items;
  }
  void memo_put(uint64_t index) { memo_[index] = top(); }
  Value* memo_get(uint64_t index) {
    const auto it = memo_.find(index);
    if (it == memo_.end()) bad("memo entry " + std::to_string(index) + " was never stored");
    return it->second;
  }
  uint64_t decimal_index() {
    const std::string s = line();
    char* end = nullptr;
    const unsigned long long v = std::strtoull(s.c_str(), &end, 10);
    if (s.empty() || *end != '\0') bad("malformed memo index");
    return v;
  }
  void append_to(Value* target, const std::vector<const Value*>& vs) {
    if (target->kind == Kind::List) target->items.insert(target->items.end(), vs.begin(), vs.end());
    else if (target->kind == Kind::Object) target->elements.insert(target->elements.end(), vs.begin(), vs.end());
    else bad("APPEND to something that is not a list");
  }
  void set_items(Value* target, const std::vector<const Value*>& kv) {
    if (kv.size() % 2) bad("odd number of items for a dict");
    if (target->kind != Kind::Dict && target->kind != Kind::Object) bad("SETITEM on something that is not a dict");
    for (size_t i = 0; i < kv.size(); i += 2) target->entries.emplace_back(kv[i], kv[i + 1]);
  }

  // One opcode; true at STOP.
  bool step(uint8_t op) {
    switch (op) {
      case 0x80: {  // PROTO
        const uint8_t v = u8();
        if (v > 5) bad("pickle protocol " + std::to_string(v) + " (this reader knows 0-5)");
        return false;
      }
      case 0x95: le(8); return false;  // FRAME: framing is transparent to a reader of the whole buffer
      case '(':
        if (marks_.size() >= lim_.max_depth) bad("nesting deeper than " + std::to_string(lim_.max_depth));
        marks_.push_back(stack_.size());
        return false;
      case '.': return true;  // STOP
      case '0':               // POP (or, on an empty frame, the MARK itself, as Python does)
        if (!marks_.empty() && stack_.size() == marks_.back()) pop_mark();
        else pop();
        return false;
      case '1': pop_mark(); return false;  // POP_MARK
      case '2': push(top()); return false;  // DUP
      case 'N': push(make(Kind::None)); return false;
      case 0x88:
      case 0x89: {
        Value* b = push(make(Kind::Bool));
        b->boolean = op == 0x88;
        return false;
      }
      case 'I': {  // INT; "00"/"01" are protocol 0's booleans
        const std::string s = line();
        if (s == "00" || s == "01") {
          Value* b = push(make(Kind::Bool));
          b->boolean = s == "01";
        } else {
          push(decimal_value(s));
        }
        return false;
      }
      case 'J': push(integer_value(int32_t(uint32_t(le(4))))); return false;  // BININT
      case 'K': push(integer_value(u8())); return false;                      // BININT1
      case 'M': push(integer_value(int64_t(le(2)))); return false;            // BININT2
      case 'L': push(decimal_value(line())); return false;                    // LONG
      case 0x8a: {                                                           // LONG1
        const uint8_t n = u8();
        push(long_value(take(n)));
        return false;
      }
      case 0x8b: {  // LONG4
        const int32_t n = int32_t(uint32_t(le(4)));
        if (n < 0) bad("negative length");
        push(long_value(take(uint64_t(n))));
        return false;
      }
      case 'F': {  // FLOAT
        const std::string s = line();
        char* end = nullptr;
        const double v = std::strtod(s.c_str(), &end);
        if (s.empty() || *end != '\0') bad("malformed float");
        push(make(Kind::Float))->real = v;
        return false;
      }
      case 'G': {  // BINFLOAT: big-endian IEEE double
        need(8);
        uint64_t u = 0;
        for (int i = 0; i < 8; ++i) u = u << 8 | d_[pos_ + size_t(i)];
        pos_ += 8;
        double v;
        std::memcpy(&v, &u, 8);
        push(make(Kind::Float))->real = v;
        return false;
      }
      case 'S': push(string_value(Kind::String, unquote(line()))); return false;  // STRING
      case 'T': {                                                                // BINSTRING
        const int32_t n = int32_t(uint32_t(le(4)));
        if (n < 0) bad("negative length");
        push(string_value(Kind::String, take(uint64_t(n))));
        return false;
      }
      case 'U': push(string_value(Kind::String, take(u8()))); return false;       // SHORT_BINSTRING
      case 'V': push(string_value(Kind::String, line())); return false;           // UNICODE (escapes kept)
      case 'X': push(string_value(Kind::String, take(le(4)))); return false;      // BINUNICODE
      case 0x8c: push(string_value(Kind::String, take(u8()))); return false;      // SHORT_BINUNICODE
      case 0x8d: push(string_value(Kind::String, take(le(8)))); return false;     // BINUNICODE8
      case 'B': push(string_value(Kind::Bytes, take(le(4)))); return false;       // BINBYTES
      case 'C': push(string_value(Kind::Bytes, take(u8()))); return false;        // SHORT_BINBYTES
      case 0x8e:                                                                  // BINBYTES8
      case 0x96: push(string_value(Kind::Bytes, take(le(8)))); return false;      // BYTEARRAY8
      case ']': push(make(Kind::List)); return false;
      case ')': push(make(Kind::Tuple)); return false;
      case '}': push(make(Kind::Dict)); return false;
      case 0x8f: push(make(Kind::Set)); return false;
      case 'l':
      case 't':
      case 0x91: {  // LIST, TUPLE, FROZENSET from the items above the mark
        std::vector<const Value*> items = pop_mark();
        push(make(op == 'l' ? Kind::List : op == 't' ? Kind::Tuple : Kind::Set))->items = std::move(items);
        return false;
      }
      case 0x85:
      case 0x86:
      case 0x87: {  // TUPLE1..3
        const size_t k = size_t(op - 0x84);
        std::vector<const Value*> items(k);
        for (size_t i = k; i-- > 0;) items[i] = pop();
        push(make(Kind::Tuple))->items = std::move(items);
        return false;
      }
      case 'd': {  // DICT
        const std::vector<const Value*> kv = pop_mark();
        set_items(push(make(Kind::Dict)), kv);
        return false;
      }
      case 'a': {  // APPEND
        const Value* v = pop();
        append_to(top(), {v});
        return false;
      }
      case 'e': {  // APPENDS
        const std::vector<const Value*> vs = pop_mark();
        append_to(top(), vs);
        return false;
      }
      case 's': {  // SETITEM
        const Value* v = pop();
        const Value* k = pop();
        set_items(top(), {k, v});
        return false;
      }
      case 'u': {  // SETITEMS
        const std::vector<const Value*> kv = pop_mark();
        set_items(top(), kv);
        return false;
      }
      case 0x90: {  // ADDITEMS
        const std::vector<const Value*> vs = pop_mark();
        Value* s = top();
        if (s->kind != Kind::Set) bad("ADDITEMS to something that is not a set");
        s->items.insert(s->items.end(), vs.begin(), vs.end());
        return false;
      }
      case 'c': {  // GLOBAL
        std::string module = line();
        const std::string name = line();
        push(string_value(Kind::Global, module + "." + name));
        return false;
      }
      case 0x93: {  // STACK_GLOBAL
        const Value* name = pop();
        const Value* module = pop();
        if (!name->is_string() || !module->is_string()) bad("STACK_GLOBAL needs two strings");
        push(string_value(Kind::Global, module->text + "." + name->text));
        return false;
      }
      case 'R': {  // REDUCE: callable(*args), recorded, not called
        const Value* args = pop();
        const Value* callable = pop();
        push(object(callable, tuple_items(args, this, "REDUCE")));
        return false;
      }
      case 0x81: {  // NEWOBJ: cls.__new__(cls, *args)
        const Value* args = pop();
        const Value* cls = pop();
        push(object(cls, tuple_items(args, this, "NEWOBJ")));
        return false;
      }
      case 0x92: {  // NEWOBJ_EX: keyword arguments are not kept
        pop();
        const Value* args = pop();
        const Value* cls = pop();
        push(object(cls, tuple_items(args, this, "NEWOBJ_EX")));
        return false;
      }
      case 'o': {  // OBJ: MARK cls args...
        std::vector<const Value*> items = pop_mark();
        if (items.empty()) bad("OBJ without a class");
        const Value* cls = items.front();
        items.erase(items.begin());
        push(object(cls, std::move(items)));
        return false;
      }
      case 'i': {  // INST: module\nname\n, MARK args...
        std::string module = line();
        const std::string name = line();
        const Value* cls = string_value(Kind::Global, module + "." + name);
        push(object(cls, pop_mark()));
        return false;
      }
      case 'b': {  // BUILD: the state an object would be given (kept on objects, ignored elsewhere)
        const Value* state = pop();
        Value* target = top();
        if (target->kind == Kind::Object) target->state = state;
        return false;
      }
      case 'P': {  // PERSID
        Value* p = push(make(Kind::PersistentId));
        p->state = string_value(Kind::String, line());
        return false;
      }
      case 'Q': {  // BINPERSID
        const Value* id = pop();
        push(make(Kind::PersistentId))->state = id;
        return false;
      }
      case 'g': push(memo_get(decimal_index())); return false;  // GET
      case 'h': push(memo_get(u8())); return false;             // BINGET
      case 'j': push(memo_get(le(4))); return false;            // LONG_BINGET
      case 'p': memo_put(decimal_index()); return false;        // PUT
      case 'q': memo_put(u8()); return false;                   // BINPUT
      case 'r': memo_put(le(4)); return false;                  // LONG_BINPUT
      case 0x94: memo_put(memo_.size()); return false;          // MEMOIZE
      case 0x82:
      case 0x83:
      case 0x84: bad("copyreg extension codes (EXT1/2/4) are not supported");
      case 0x97:
      case 0x98: bad("out-of-band buffers (protocol 5) are not supported");
      default: {
        char hex[8];
        std::snprintf(hex, sizeof hex, "0x%02x", op);
        bad(std::string("unknown opcode ") + hex);
      }
    }
  }

  const uint8_t* d_;
  size_t n_;
  size_t pos_ = 0, op_at_ = 0;
  Limits lim_;
  std::deque<Value>& arena_;
  std::vector<Value*> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, Value*> memo_;
};

void render(const Value* v, std::string& out, size_t depth, size_t max_chars) {
  if (out.size() > max_chars) return;
  if (!v) {
    out += "?";
    return;
  }
  auto list = [&](const std::vector<const Value*>& items, const char* open, const char* close) {
    out += open;
    for (size_t i = 0; i < items.size() && out.size() <= max_chars; ++i) {
      if (i) out += ", ";
      render(items[i], out, depth + 1, max_chars);
    }
    out += close;
  };
  if (depth > 6) {
    out += "...";
    return;
  }
  switch (v->kind) {
    case Kind::None: out += "None"; break;
    case Kind::Bool: out += v->boolean ? "True" : "False"; break;
    case Kind::Int: out += v->big_integer ? std::string("<big int>") : std::to_string(v->integer); break;
    case Kind::Float: {
      char b[32];
      std::snprintf(b, sizeof b, "%.17g", v->real);
      out += b;
      break;
    }
    case Kind::String: out += "'" + v->text.substr(0, max_chars) + "'"; break;
    case Kind::Bytes: out += "b<" + std::to_string(v->text.size()) + " bytes>"; break;
    case Kind::List: list(v->items, "[", "]"); break;
    case Kind::Tuple: list(v->items, "(", v->items.size() == 1 ? ",)" : ")"); break;
    case Kind::Set: list(v->items, "{", "}"); break;
    case Kind::Dict:
      out += "{";
      for (size_t i = 0; i < v->entries.size() && out.size() <= max_chars; ++i) {
        if (i) out += ", ";
        render(v->entries[i].first, out, depth + 1, max_chars);
        out += ": ";
        render(v->entries[i].second, out, depth + 1, max_chars);
      }
      out += "}";
      break;
    case Kind::Global: out += v->text; break;
    case Kind::Object:
      render(v->callable, out, depth + 1, max_chars);
      list(v->items, "(", ")");
      break;
    case Kind::PersistentId:
      out += "persistent_id";
      list({v->state}, "(", ")");
      break;
  }
}

}  // namespace

Document parse(const uint8_t* data, size_t size, const Limits& limits) {
  Document doc;
  Parser p(data, size, limits, doc.arena_);
  doc.root_ = p.run();
  return doc;
}

std::string repr(const Value& v, size_t max_chars) {
  std::string out;
  render(&v, out, 0, max_chars);
  if (out.size() > max_chars) out = out.substr(0, max_chars) + "...";
  return out;
}

}  // namespace skyreg::io::pickle
