// The network's configuration against the released MASt3R checkpoint's layout (torch-free): every
// tensor name and shape of MASt3R_ViTLarge_BaseDecoder_512_catmlpdpt_metric.pth, as the public
// reference code builds it (tests/data/mast3r_official/layout.json).
#include <gtest/gtest.h>

#include <map>
#include <set>
#include <string>
#include <vector>

#include "skyreg/io/json.hpp"
#include "skyreg/model/config.hpp"
#include "test_util.hpp"

using namespace skyreg;
using namespace skyreg::model;

namespace {
const std::string kLayout = std::string(SKYREG_TEST_DATA) + "/mast3r_official/layout.json";

std::map<std::string, std::vector<int64_t>> released_shapes(const nlohmann::json& j) {
  std::map<std::string, std::vector<int64_t>> s;
  for (const auto& [name, shape] : j.at("tensors").items()) s[name] = shape.get<std::vector<int64_t>>();
  return s;
}
}  // namespace

TEST(Mast3rLayout, TheOfficialConfigurationHasTheReleasedCheckpointsTensorsNameForName) {
  const auto j = io::read_json(kLayout);
  const Mast3rConfig c = parse_mast3r_config(j.at("constructor").get<std::string>());
  const auto released = released_shapes(j);
  ASSERT_EQ(released.size(), 1017u);
  EXPECT_NO_THROW(check_weights_layout(c, released, kLayout));
  // Name for name: each released tensor is one the network has (directly or by the reference's
  // second name for it), with its shape, and the network has no other.
  const auto aliases = parameter_aliases(c);
  std::map<std::string, std::vector<int64_t>> specs;
  for (const ParameterSpec& p : parameter_specs(c)) specs[p.name] = p.shape;
  std::set<std::string> covered;
  for (const auto& [name, shape] : released) {
    const auto a = aliases.find(name);
    const std::string canon = a == aliases.end() ? name : a->second;
    ASSERT_TRUE(specs.count(canon)) << name;
    EXPECT_EQ(specs.at(canon), shape) << name;
    covered.insert(canon);
  }
  EXPECT_EQ(covered.size(), specs.size());
  // The tensor the tiny fixture could not tell apart: sized by the decoder, not the encoder.
  EXPECT_EQ(specs.at("mask_token"), (std::vector<int64_t>{1, 1, 768}));
  EXPECT_EQ(c.enc_embed_dim, 1024);
  // The "official" preset (skyreg train --config official) has the same tensors.
  std::map<std::string, std::vector<int64_t>> preset;
  for (const ParameterSpec& p : parameter_specs(preset_config("official"))) preset[p.name] = p.shape;
  EXPECT_EQ(preset, specs);
  // A checkpoint whose mask_token has the encoder's width is refused, naming it.
  auto wrong = released;
  wrong["mask_token"] = {1, 1, 1024};
  const std::string e = test::error_of([&] { check_weights_layout(c, wrong, "wrong.safetensors"); });
  EXPECT_NE(e.find("mask_token (1, 1, 1024) instead of (1, 1, 768)"), std::string::npos) << e;
}
