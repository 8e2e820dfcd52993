#include "skyreg/model/config.hpp"

#include <cctype>
#include <cmath>
#include <nlohmann/json.hpp>
#include <sstream>
#include <utility>
#include <vector>

#include "skyreg/core/error.hpp"

namespace skyreg::model {

namespace {

// A Python literal as the reference writes it in constructor strings: numbers (inf included),
// quoted strings, True/False/None, tuples and lists. Enough for repr() of the model's arguments;
// anything else is refused rather than guessed.
struct Value {
  enum Kind { Number, String, Bool, None, List } kind = None;
  double number = 0;
  bool is_int = false;
  std::string text;
  std::vector<Value> items;
};

class Parser {
 public:
  explicit Parser(const std::string& s) : s_(s) {}

  // name(key=value, ...) or just key=value, ... when `bare`
  std::string call(std::map<std::string, Value>& kwargs, bool bare) {
    std::string name;
    skip();
    if (!bare) {
      name = identifier();
      expect('(');
    }
    skip();
    while (pos_ < s_.size() && s_[pos_] != ')') {
      const std::string key = identifier();
      expect('=');
      if (kwargs.count(key)) error("argument '" + key + "' given twice");
      kwargs[key] = value(0);
      skip();
      if (pos_ < s_.size() && s_[pos_] == ',') ++pos_;
      else break;
      skip();
    }
    if (!bare) expect(')');
    skip();
    if (pos_ != s_.size()) error("unexpected text after the configuration");
    return name;
  }

 private:
  [[noreturn]] void error(const std::string& what) const {
    fail("model configuration: " + what + " at character " + std::to_string(pos_) + " of \"" +
         s_.substr(0, 200) + (s_.size() > 200 ? "...\"" : "\""));
  }
  void skip() {
    while (pos_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[pos_]))) ++pos_;
  }
  void expect(char c) {
    skip();
    if (pos_ >= s_.size() || s_[pos_] != c) error(std::string("expected '") + c + "'");
    ++pos_;
  }
  std::string identifier() {
    skip();
    const size_t b = pos_;
    while (pos_ < s_.size() && (std::isalnum(static_cast<unsigned char>(s_[pos_])) || s_[pos_] == '_')) ++pos_;
    if (b == pos_ || std::isdigit(static_cast<unsigned char>(s_[b]))) error("expected a name");
    return s_.substr(b, pos_ - b);
  }
  Value value(int depth) {
    if (depth > 16) error("nesting too deep");
    skip();
    if (pos_ >= s_.size()) error("expected a value");
    Value v;
    const char c = s_[pos_];
    if (c == '(' || c == '[') {
      const char close = c == '(' ? ')' : ']';
      ++pos_;
      v.kind = Value::List;
      skip();
      while (pos_ < s_.size() && s_[pos_] != close) {
        v.items.push_back(value(depth + 1));
        skip();
        if (pos_ < s_.size() && s_[pos_] == ',') ++pos_;
        else break;
        skip();
      }
      expect(close);
      return v;
    }
    if (c == '\'' || c == '"') {
      ++pos_;
      v.kind = Value::String;
      while (pos_ < s_.size() && s_[pos_] != c) v.text += s_[pos_++];
      if (pos_ >= s_.size()) error("unterminated string");
      ++pos_;
      return v;
    }
    if (std::isalpha(static_cast<unsigned char>(c))) {
      const std::string id = identifier();
      if (id == "True" || id == "False") {
        v.kind = Value::Bool;
        v.number = id == "True";
      } else if (id == "None") {
        v.kind = Value::None;
      } else if (id == "inf") {
        v.kind = Value::Number;
        v.number = INFINITY;
      } else {
        error("unsupported value '" + id + "'");
      }
      return v;
    }
    // A number, possibly signed, possibly -inf.
    const size_t b = pos_;
    if (c == '-' || c == '+') ++pos_;
    if (s_.compare(pos_, 3, "inf") == 0) {
      pos_ += 3;
      v.kind = Value::Number;
      v.number = c == '-' ? -INFINITY : INFINITY;
      return v;
    }
    while (pos_ < s_.size() && (std::isdigit(static_cast<unsigned char>(s_[pos_])) || s_[pos_] == '.' ||
                                s_[pos_] == 'e' || s_[pos_] == 'E' ||
                                ((s_[pos_] == '-' || s_[pos_] == '+') && (s_[pos_ - 1] == 'e' || s_[pos_ - 1] == 'E'))))
      ++pos_;
    const std::string num = s_.substr(b, pos_ - b);
    size_t used = 0;
    try {
      v.number = std::stod(num, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (num.empty() || used != num.size()) error("expected a value");
    v.kind = Value::Number;
    v.is_int = num.find_first_of(".eE") == std::string::npos;
    return v;
  }

  const std::string& s_;
  size_t pos_ = 0;
};

int as_int(const std::string& key, const Value& v, int lo, int hi) {
  if (v.kind != Value::Number || !v.is_int || v.number < lo || v.number > hi)
    fail("model configuration: '" + key + "' must be an integer in [" + std::to_string(lo) + ", " +
         std::to_string(hi) + "]");
  return int(v.number);
}
double as_number(const std::string& key, const Value& v) {
  if (v.kind != Value::Number || !std::isfinite(v.number)) fail("model configuration: '" + key + "' must be a number");
  return v.number;
}
std::string as_string(const std::string& key, const Value& v) {
  if (v.kind != Value::String) fail("model configuration: '" + key + "' must be a string");
  return v.text;
}
bool as_bool(const std::string& key, const Value& v) {
  if (v.kind != Value::Bool) fail("model configuration: '" + key + "' must be True or False");
  return v.number != 0;
}
RegressionMode as_mode(const std::string& key, const Value& v) {
  if (v.kind != Value::List || v.items.size() != 3 || v.items[0].kind != Value::String ||
      v.items[1].kind != Value::Number || v.items[2].kind != Value::Number)
    fail("model configuration: '" + key + "' must look like ('exp', vmin, vmax)");
  return {v.items[0].text, v.items[1].number, v.items[2].number};
}

void apply(Mast3rConfig& c, const std::string& k, const Value& v) {
  constexpr int kMaxDim = 1 << 16, kMaxDepth = 1024;
  if (k == "enc_embed_dim") c.enc_embed_dim = as_int(k, v, 1, kMaxDim);
  else if (k == "enc_depth") c.enc_depth = as_int(k, v, 0, kMaxDepth);
  else if (k == "enc_num_heads") c.enc_num_heads = as_int(k, v, 1, kMaxDim);
  else if (k == "dec_embed_dim") c.dec_embed_dim = as_int(k, v, 1, kMaxDim);
  else if (k == "dec_depth") c.dec_depth = as_int(k, v, 1, kMaxDepth);
  else if (k == "dec_num_heads") c.dec_num_heads = as_int(k, v, 1, kMaxDim);
  else if (k == "mlp_ratio") c.mlp_ratio = as_number(k, v);
  else if (k == "patch_size") c.patch_size = as_int(k, v, 1, 1024);
  else if (k == "pos_embed") {
    const std::string p = as_string(k, v);
    if (p.rfind("RoPE", 0) != 0) fail("model configuration: pos_embed '" + p + "' is not supported (only RoPE<freq>)");
    try {
      size_t used = 0;
      c.rope_freq = std::stod(p.substr(4), &used);
      if (used != p.size() - 4 || !(c.rope_freq > 0)) throw std::invalid_argument(p);
    } catch (const std::exception&) {
      fail("model configuration: pos_embed '" + p + "' needs a positive frequency, e.g. RoPE100");
    }
  } else if (k == "patch_embed_cls") {
    const std::string p = as_string(k, v);
    if (p != "PatchEmbedDust3R" && p != "ManyAR_PatchEmbed")
      fail("model configuration: patch_embed_cls '" + p + "' is not supported");
  } else if (k == "img_size") {
    if (v.kind == Value::Number) c.img_size = {as_int(k, v, 1, 1 << 16), as_int(k, v, 1, 1 << 16)};
    else if (v.kind == Value::List && v.items.size() == 2)
      c.img_size = {as_int(k, v.items[0], 1, 1 << 16), as_int(k, v.items[1], 1, 1 << 16)};
    else fail("model configuration: img_size must be an integer or (H, W)");
  } else if (k == "head_type") {
    c.head_type = as_string(k, v);
    if (c.head_type != "catmlp+dpt" && c.head_type != "dpt")
      fail("model configuration: head_type '" + c.head_type + "' is not supported (catmlp+dpt, dpt)");
  } else if (k == "output_mode") {
    c.output_mode = as_string(k, v);
    if (c.output_mode == "pts3d") c.desc_dim = 0;
    else if (c.output_mode.rfind("pts3d+desc", 0) == 0) {
      const std::string d = c.output_mode.substr(10);
      if (d.empty() || d.size() > 5 || d.find_first_not_of("0123456789") != std::string::npos || std::stoi(d) < 1)
        fail("model configuration: output_mode '" + c.output_mode + "' needs a descriptor size");
      c.desc_dim = std::stoi(d);
    } else fail("model configuration: output_mode '" + c.output_mode + "' is not supported");
  } else if (k == "depth_mode") c.depth_mode = as_mode(k, v);
  else if (k == "conf_mode") {
    if (v.kind == Value::None) c.has_conf = false;
    else c.conf_mode = as_mode(k, v), c.has_conf = true;
  } else if (k == "desc_conf_mode") c.desc_conf_mode = as_mode(k, v);
  else if (k == "two_confs") c.two_confs = as_bool(k, v);
  else if (k == "desc_mode") c.desc_mode = as_string(k, v);
  else if (k == "landscape_only") c.landscape_only = as_bool(k, v);
  else if (k == "feature_dim") c.dpt_feature_dim = as_int(k, v, 2, kMaxDim);
  else if (k == "last_dim") c.dpt_last_dim = as_int(k, v, 1, kMaxDim);
  else if (k == "layer_dims") {
    if (v.kind != Value::List || v.items.size() != 4) fail("model configuration: layer_dims must list 4 integers");
    for (int i = 0; i < 4; ++i) c.dpt_layer_dims[size_t(i)] = as_int(k, v.items[size_t(i)], 1, kMaxDim);
  } else if (k == "freeze" || k == "norm_im2_in_dec" || k == "mask_ratio") {
    // Training-time options of the reference with no effect on inference.
  } else {
    fail("model configuration: unknown argument '" + k + "'");
  }
}

std::string mode_string(const RegressionMode& m) {
  auto num = [](double x) {
    if (std::isinf(x)) return std::string(x < 0 ? "-inf" : "inf");
    std::ostringstream o;
    o << x;
    return o.str();
  };
  return "('" + m.mode + "', " + num(m.vmin) + ", " + num(m.vmax) + ")";
}
}  // namespace

void Mast3rConfig::validate() const {
  auto need = [](bool ok, const std::string& what) {
    if (!ok) fail("model configuration: " + what);
  };
  need(enc_embed_dim % enc_num_heads == 0, "enc_embed_dim must be a multiple of enc_num_heads");
  need(dec_embed_dim % dec_num_heads == 0, "dec_embed_dim must be a multiple of dec_num_heads");
  // RoPE2D splits each head in two halves (y, x), each rotated in pairs.
  need((enc_embed_dim / enc_num_heads) % 4 == 0, "encoder head dimension must be a multiple of 4 (RoPE2D)");
  need((dec_embed_dim / dec_num_heads) % 4 == 0, "decoder head dimension must be a multiple of 4 (RoPE2D)");
  need(dec_depth >= 4, "dec_depth must be at least 4 (the DPT head hooks four decoder layers)");
  need(patch_size == 16, "patch_size must be 16 (the DPT head's upsampling is built for it)");
  need(mlp_ratio > 0 && mlp_ratio < 64, "mlp_ratio out of range");
  need(dpt_feature_dim % 2 == 0, "feature_dim must be even");
  need(depth_mode.mode == "exp" || depth_mode.mode == "square" || depth_mode.mode == "linear",
       "depth_mode must be exp, square or linear");
  need(std::isinf(depth_mode.vmin) && std::isinf(depth_mode.vmax), "bounded depth_mode is not supported");
  for (const RegressionMode* m : {&conf_mode, &desc_conf_mode})
    need(m->mode == "exp" || m->mode == "sigmoid", "confidence modes must be exp or sigmoid");
  need(head_type == "dpt" ? desc_dim == 0 : desc_dim > 0, "head_type and output_mode disagree");
  need(desc_dim == 0 || desc_mode == "norm", "desc_mode must be 'norm'");
  need(arch == "AsymmetricMASt3R" || head_type == "dpt", "AsymmetricCroCo3DStereo has no descriptor head");
}

std::string Mast3rConfig::constructor_string() const {
  std::ostringstream o;
  o << arch << "(enc_depth=" << enc_depth << ", dec_depth=" << dec_depth << ", enc_embed_dim=" << enc_embed_dim
    << ", dec_embed_dim=" << dec_embed_dim << ", enc_num_heads=" << enc_num_heads << ", dec_num_heads=" << dec_num_heads
    << ", mlp_ratio=" << mlp_ratio << ", pos_embed='RoPE" << rope_freq << "', patch_embed_cls='PatchEmbedDust3R'"
    << ", img_size=(" << img_size[0] << ", " << img_size[1] << "), head_type='" << head_type << "', output_mode='"
    << output_mode << "', depth_mode=" << mode_string(depth_mode)
    << ", conf_mode=" << (has_conf ? mode_string(conf_mode) : std::string("None"));
  if (desc_dim > 0)
    o << ", two_confs=" << (two_confs ? "True" : "False") << ", desc_conf_mode=" << mode_string(desc_conf_mode);
  o << ", landscape_only=" << (landscape_only ? "True" : "False") << ", feature_dim=" << dpt_feature_dim
    << ", last_dim=" << dpt_last_dim << ", layer_dims=[" << dpt_layer_dims[0] << ", " << dpt_layer_dims[1] << ", "
    << dpt_layer_dims[2] << ", " << dpt_layer_dims[3] << "])";
  return o.str();
}

Mast3rConfig parse_mast3r_config(const std::string& constructor, const std::string& overrides) {
  Mast3rConfig c;
  std::map<std::string, Value> kw;
  c.arch = Parser(constructor).call(kw, false);
  if (c.arch == "AsymmetricCroCo3DStereo") {
    // DUSt3R's defaults: a DPT head for points + confidence, no descriptors.
    c.head_type = "dpt";
    c.output_mode = "pts3d";
    c.desc_dim = 0;
    c.two_confs = false;
  } else if (c.arch != "AsymmetricMASt3R") {
    fail("model configuration: unknown architecture '" + c.arch + "' (AsymmetricMASt3R, AsymmetricCroCo3DStereo)");
  }
  for (const auto& [k, v] : kw) apply(c, k, v);
  if (!overrides.empty()) {
    std::map<std::string, Value> ov;
    Parser(overrides).call(ov, true);
    for (const auto& [k, v] : ov) apply(c, k, v);
  }
  c.validate();
  return c;
}

Mast3rConfig config_from_metadata(const std::map<std::string, std::string>& metadata, const std::string& path) {
  const auto m = metadata.find("model");
  if (m == metadata.end())
    fail(path, "says no model configuration (a .pth's args.model, a .safetensors' 'model' metadata): give its "
               "constructor string, e.g. skyreg model convert IN OUT --model \"AsymmetricMASt3R(...)\"");
  const auto h = metadata.find("head_overrides");
  Mast3rConfig c;
  try {
    c = parse_mast3r_config(m->second, h == metadata.end() ? "" : h->second);
    const auto j = metadata.find("config");
    if (j != metadata.end()) {
      const nlohmann::json cfg = nlohmann::json::parse(j->second);
      if (!cfg.is_object()) fail("model configuration: metadata 'config' must be a JSON object");
      std::string kv;
      for (const auto& [k, v] : cfg.items()) {
        if (!kv.empty()) kv += ",";
        if (v.is_string()) kv += k + "='" + v.get<std::string>() + "'";
        else if (v.is_boolean()) kv += k + "=" + (v.get<bool>() ? "True" : "False");
        else kv += k + "=" + v.dump();
      }
      std::map<std::string, Value> ov;
      Parser(kv).call(ov, true);
      for (const auto& [k, v] : ov) apply(c, k, v);
      c.validate();
    }
  } catch (const nlohmann::json::exception& e) {
    fail(path, std::string("metadata 'config' is not valid JSON: ") + e.what());
  } catch (const Error& e) {
    fail(path, e.what());
  }
  return c;
}

Mast3rConfig config_from_checkpoint(const std::map<std::string, std::string>& metadata,
                                    const std::map<std::string, std::vector<int64_t>>& shapes, const std::string& path) {
  if (!metadata.count("model") && metadata.count("format") && metadata.at("format") == "pytorch")
    fail(path, "the checkpoint has no args.model (the reference constructor string); give it with "
               "`skyreg model convert " + path + " OUT.safetensors --model \"AsymmetricMASt3R(...)\"`");
  Mast3rConfig c = config_from_metadata(metadata, path);
  if (metadata.count("head_overrides") || metadata.count("config")) return c;
  // The reference builds its DPT heads with sizes that are not constructor arguments (dpt_args), so a
  // checkpoint with other head sizes says so only through its tensors: read them from the first head.
  const std::string dpt = "downstream_head1.dpt.";
  std::array<int64_t, 5> dims{};
  for (int k = 0; k < 4; ++k) {
    const auto it = shapes.find(dpt + "scratch.layer" + std::to_string(k + 1) + "_rn.weight");
    if (it == shapes.end() || it->second.size() != 4) return c;
    if (k > 0 && it->second[0] != dims[4]) return c;
    dims[size_t(k)] = it->second[1];
    dims[4] = it->second[0];
  }
  const auto last = shapes.find(dpt + "head.2.weight");
  if (last == shapes.end() || last->second.size() != 4) return c;
  auto in_range = [](int64_t v) { return v >= 1 && v <= (1 << 16); };
  for (const int64_t d : dims)
    if (!in_range(d)) return c;
  if (!in_range(last->second[0])) return c;
  Mast3rConfig inferred = c;
  for (size_t k = 0; k < 4; ++k) inferred.dpt_layer_dims[k] = int(dims[k]);
  inferred.dpt_feature_dim = int(dims[4]);
  inferred.dpt_last_dim = int(last->second[0]);
  try {
    inferred.validate();
  } catch (const Error&) {
    return c;  // the strict layout check names what is wrong
  }
  return inferred;
}

Mast3rConfig preset_config(const std::string& name) {
  if (name == "official")
    return parse_mast3r_config(
        "AsymmetricMASt3R(enc_depth=24, dec_depth=12, enc_embed_dim=1024, dec_embed_dim=768, enc_num_heads=16, "
        "dec_num_heads=12, pos_embed='RoPE100', patch_embed_cls='PatchEmbedDust3R', img_size=(512, 512), "
        "head_type='catmlp+dpt', output_mode='pts3d+desc24', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, "
        "inf), landscape_only=False, two_confs=True, desc_conf_mode=('exp', 0, inf))");
  if (name == "tiny")
    return parse_mast3r_config(
        "AsymmetricMASt3R(enc_depth=2, dec_depth=10, enc_embed_dim=32, dec_embed_dim=32, enc_num_heads=2, "
        "dec_num_heads=2, pos_embed='RoPE100', patch_embed_cls='PatchEmbedDust3R', img_size=(64, 64), "
        "head_type='catmlp+dpt', output_mode='pts3d+desc24', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, "
        "inf), two_confs=True, desc_conf_mode=('exp', 0, inf), landscape_only=False)",
        "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]");
  fail("unknown model preset '" + name + "' (official, tiny)");
}

namespace {

void add_linear(std::vector<ParameterSpec>& s, const std::string& p, int64_t in, int64_t out) {
  s.push_back({p + ".weight", {out, in}});
  s.push_back({p + ".bias", {out}});
}
void add_norm(std::vector<ParameterSpec>& s, const std::string& p, int64_t dim) {
  s.push_back({p + ".weight", {dim}});
  s.push_back({p + ".bias", {dim}});
}
void add_conv(std::vector<ParameterSpec>& s, const std::string& p, int64_t in, int64_t out, int64_t k, bool bias = true) {
  s.push_back({p + ".weight", {out, in, k, k}});
  if (bias) s.push_back({p + ".bias", {out}});
}
void add_deconv(std::vector<ParameterSpec>& s, const std::string& p, int64_t ch, int64_t k) {
  s.push_back({p + ".weight", {ch, ch, k, k}});  // ConvTranspose2d: (in, out, kh, kw)
  s.push_back({p + ".bias", {ch}});
}
void add_mlp(std::vector<ParameterSpec>& s, const std::string& p, int64_t dim, int64_t hidden, int64_t out) {
  add_linear(s, p + ".fc1", dim, hidden);
  add_linear(s, p + ".fc2", hidden, out);
}

int64_t mlp_hidden(const Mast3rConfig& c, int64_t dim) { return int64_t(double(dim) * c.mlp_ratio); }

}  // namespace

std::vector<ParameterSpec> parameter_specs(const Mast3rConfig& c) {
  std::vector<ParameterSpec> s;
  const int64_t E = c.enc_embed_dim, D = c.dec_embed_dim;
  add_conv(s, "patch_embed.proj", 3, E, c.patch_size);
  s.push_back({"mask_token", {1, 1, D}});  // the reference sizes it by the decoder (1, 1, 768 in the release)
  for (int i = 0; i < c.enc_depth; ++i) {
    const std::string p = "enc_blocks." + std::to_string(i);
    add_norm(s, p + ".norm1", E);
    add_linear(s, p + ".attn.qkv", E, 3 * E);
    add_linear(s, p + ".attn.proj", E, E);
    add_norm(s, p + ".norm2", E);
    add_mlp(s, p + ".mlp", E, mlp_hidden(c, E), E);
  }
  add_norm(s, "enc_norm", E);
  add_linear(s, "decoder_embed", E, D);
  for (const char* blocks : {"dec_blocks", "dec_blocks2"})
    for (int i = 0; i < c.dec_depth; ++i) {
      const std::string p = std::string(blocks) + "." + std::to_string(i);
      add_norm(s, p + ".norm1", D);
      add_linear(s, p + ".attn.qkv", D, 3 * D);
      add_linear(s, p + ".attn.proj", D, D);
      for (const char* k : {"projq", "projk", "projv", "proj"}) add_linear(s, p + ".cross_attn." + k, D, D);
      add_norm(s, p + ".norm2", D);
      add_norm(s, p + ".norm3", D);
      add_norm(s, p + ".norm_y", D);
      add_mlp(s, p + ".mlp", D, mlp_hidden(c, D), D);
    }
  add_norm(s, "dec_norm", D);
  const int64_t Fd = c.dpt_feature_dim;
  const auto& L = c.dpt_layer_dims;
  const int64_t tokens[4] = {E, D, D, D};
  for (int h = 1; h <= 2; ++h) {
    const std::string p = "downstream_head" + std::to_string(h) + ".";
    const std::string dpt = p + "dpt.";
    add_conv(s, dpt + "act_postprocess.0.0", tokens[0], L[0], 1);
    add_deconv(s, dpt + "act_postprocess.0.1", L[0], 4);
    add_conv(s, dpt + "act_postprocess.1.0", tokens[1], L[1], 1);
    add_deconv(s, dpt + "act_postprocess.1.1", L[1], 2);
    add_conv(s, dpt + "act_postprocess.2.0", tokens[2], L[2], 1);
    add_conv(s, dpt + "act_postprocess.3.0", tokens[3], L[3], 1);
    add_conv(s, dpt + "act_postprocess.3.1", L[3], L[3], 3);
    add_conv(s, dpt + "head.0", Fd, Fd / 2, 3);
    add_conv(s, dpt + "head.2", Fd / 2, c.dpt_last_dim, 3);
    add_conv(s, dpt + "head.4", c.dpt_last_dim, c.dpt_out_channels(), 1);
    for (int k = 0; k < 4; ++k) add_conv(s, dpt + "scratch.layer" + std::to_string(k + 1) + "_rn", L[size_t(k)], Fd, 3, false);
    for (int k = 1; k <= 4; ++k) {
      const std::string r = dpt + "scratch.refinenet" + std::to_string(k) + ".";
      add_conv(s, r + "out_conv", Fd, Fd, 1);
      for (const char* u : {"resConfUnit1", "resConfUnit2"})
        for (const char* cv : {"conv1", "conv2"}) add_conv(s, r + u + "." + cv, Fd, Fd, 3);
    }
    if (c.desc_dim > 0) {
      const int64_t idim = E + D;
      add_mlp(s, p + "head_local_features", idim, 4 * idim,
              int64_t(c.local_feature_channels()) * c.patch_size * c.patch_size);
    }
  }
  return s;
}

std::map<std::string, std::string> parameter_aliases(const Mast3rConfig&) {
  std::map<std::string, std::string> a;
  for (int h = 1; h <= 2; ++h)
    for (int k = 0; k < 4; ++k) {
      const std::string p = "downstream_head" + std::to_string(h) + ".dpt.scratch.";
      a[p + "layer_rn." + std::to_string(k) + ".weight"] = p + "layer" + std::to_string(k + 1) + "_rn.weight";
    }
  return a;
}


void check_weights_layout(const Mast3rConfig& c, const std::map<std::string, std::vector<int64_t>>& shapes,
                          const std::string& source) {
  const auto aliases = parameter_aliases(c);
  std::map<std::string, std::vector<int64_t>> expected;
  for (const ParameterSpec& p : parameter_specs(c)) expected[p.name] = p.shape;
  std::vector<std::string> missing, unexpected, misshaped;
  auto dims = [](const std::vector<int64_t>& s) {
    std::string o = "(";
    for (size_t i = 0; i < s.size(); ++i) o += (i ? ", " : "") + std::to_string(s[i]);
    return o + ")";
  };
  for (const auto& [name, shape] : shapes) {
    const auto a = aliases.find(name);
    const auto e = expected.find(a == aliases.end() ? name : a->second);
    if (e == expected.end()) unexpected.push_back(name);
    else if (e->second != shape) misshaped.push_back(name + " " + dims(shape) + " instead of " + dims(e->second));
  }
  for (const auto& [name, shape] : expected) {
    (void)shape;
    bool found = shapes.count(name) != 0;
    for (const auto& [alias, canon] : aliases) found = found || (canon == name && shapes.count(alias));
    if (!found) missing.push_back(name);
  }
  if (missing.empty() && unexpected.empty() && misshaped.empty()) return;
  auto list = [](const char* what, const std::vector<std::string>& v) {
    if (v.empty()) return std::string();
    std::string s = std::string("; ") + std::to_string(v.size()) + " " + what + ": ";
    for (size_t i = 0; i < v.size() && i < 6; ++i) s += (i ? ", " : "") + v[i];
    if (v.size() > 6) s += ", ...";
    return s;
  };
  fail(source, "the weights do not match the configuration " + c.arch + " (encoder " + std::to_string(c.enc_depth) +
                   "x" + std::to_string(c.enc_embed_dim) + ", decoder " + std::to_string(c.dec_depth) + "x" +
                   std::to_string(c.dec_embed_dim) + ")" + list("missing", missing) + list("unexpected", unexpected) +
                   list("with the wrong shape", misshaped));
}

int64_t parameter_count(const Mast3rConfig& c) {
  int64_t n = 0;
  for (const ParameterSpec& p : parameter_specs(c)) {
    if (p.name == "mask_token") continue;  // training-only (masked pretraining), unused here
    int64_t k = 1;
    for (const int64_t d : p.shape) k *= d;
    n += k;
  }
  return n;
}

}  // namespace skyreg::model
