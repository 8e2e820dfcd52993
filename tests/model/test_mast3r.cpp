// The native network against the public MASt3R reference code (tests/data/mast3r_tiny, produced by
// the reference implementation on a tiny random configuration): every output within 1e-4.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "skyreg/core/error.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/model/mast3r.hpp"
#include "skyreg/model/tensor_io.hpp"

using namespace skyreg;
using namespace skyreg::model;

namespace {
const std::string kDir = std::string(SKYREG_TEST_DATA) + "/mast3r_tiny/";

// max |a-b| <= atol + rtol |b| elementwise, reported as the worst excess
void expect_close(const torch::Tensor& got, const torch::Tensor& want, const std::string& what, double atol = 1e-4,
                  double rtol = 1e-4) {
  ASSERT_EQ(got.sizes(), want.sizes()) << what;
  const torch::Tensor g = got.to(torch::kFloat64), w = want.to(torch::kFloat64);
  const double worst = ((g - w).abs() - rtol * w.abs()).max().item<double>();
  const double max_abs = (g - w).abs().max().item<double>();
  const double max_rel = ((g - w).abs() / w.abs().clamp_min(1e-6)).max().item<double>();
  EXPECT_LE(worst, atol) << what << ": max abs error " << max_abs;
  ::testing::Test::RecordProperty(what + ".max_abs_error", std::to_string(max_abs));
  std::printf("  %-28s max abs %.3g  max rel %.3g\n", what.c_str(), max_abs, max_rel);
}

struct Fixture {
  SafetensorsTensors io = read_safetensors_tensors(kDir + "io.safetensors");
  Mast3rNet net = Mast3rNet::load(kDir + "weights.safetensors");
};
Fixture& fixture() {
  static Fixture f;
  return f;
}
}  // namespace

TEST(Mast3rConfig, ParsesTheFixtureConstructorString) {
  const Mast3rConfig& c = fixture().net.config();
  EXPECT_EQ(c.enc_depth, 2);
  EXPECT_EQ(c.dec_depth, 10);
  EXPECT_EQ(c.enc_embed_dim, 32);
  EXPECT_EQ(c.desc_dim, 24);
  EXPECT_EQ(c.dpt_feature_dim, 32);
  EXPECT_EQ(c.dpt_last_dim, 16);
  EXPECT_EQ(c.dpt_layer_dims[3], 128);
  EXPECT_EQ(c.dpt_hooks()[1], 5);
  EXPECT_DOUBLE_EQ(c.conf_mode.vmin, 1.0);
  EXPECT_TRUE(std::isinf(c.depth_mode.vmax));
  // The printed configuration parses back to the same network shape.
  const Mast3rConfig back = parse_mast3r_config(c.constructor_string());
  EXPECT_EQ(back.constructor_string(), c.constructor_string());
}

TEST(Mast3r, ReproducesTheReferenceOutputs) {
  Fixture& f = fixture();
  torch::InferenceMode guard;
  const PairOutput o = f.net.forward(f.io.tensors.at("img1"), f.io.tensors.at("img2"));
  expect_close(o.enc1, f.io.tensors.at("enc1"), "enc1");
  expect_close(o.view1.pts3d, f.io.tensors.at("view1.pts3d"), "view1.pts3d");
  expect_close(o.view1.conf, f.io.tensors.at("view1.conf"), "view1.conf");
  expect_close(o.view1.desc, f.io.tensors.at("view1.desc"), "view1.desc");
  expect_close(o.view1.desc_conf, f.io.tensors.at("view1.desc_conf"), "view1.desc_conf");
  expect_close(o.view2.pts3d, f.io.tensors.at("view2.pts3d_in_other_view"), "view2.pts3d_in_other_view");
  expect_close(o.view2.conf, f.io.tensors.at("view2.conf"), "view2.conf");
  expect_close(o.view2.desc, f.io.tensors.at("view2.desc"), "view2.desc");
  expect_close(o.view2.desc_conf, f.io.tensors.at("view2.desc_conf"), "view2.desc_conf");
}
