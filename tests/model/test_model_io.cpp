// Loading, saving, batching and the learned backbones around the native network.
#include <gtest/gtest.h>
#include <torch/script.h>

#include <filesystem>
#include <cstring>
#include <fstream>
#include <iterator>

#include "skyreg/core/error.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/model/backbones.hpp"
#include "skyreg/model/preprocess.hpp"
#include "skyreg/model/runner.hpp"
#include "skyreg/model/tensor_io.hpp"
#include "skyreg/recon/pointmaps.hpp"
#include "test_util.hpp"

using namespace skyreg;
using namespace skyreg::model;
namespace fs = std::filesystem;

namespace {
const std::string kWeights = std::string(SKYREG_TEST_DATA) + "/mast3r_tiny/weights.safetensors";
const std::string kIo = std::string(SKYREG_TEST_DATA) + "/mast3r_tiny/io.safetensors";

fs::path scratch() {
  return test::scratch_dir("skyreg_test_model");
}

// The fixture's tensors and metadata, changed by `edit`, written to `name`.
std::string variant(const std::string& name, const std::function<void(std::map<std::string, torch::Tensor>&,
                                                                       std::map<std::string, std::string>&)>& edit) {
  SafetensorsTensors st = read_safetensors_tensors(kWeights);
  edit(st.tensors, st.metadata);
  std::vector<std::pair<std::string, torch::Tensor>> v(st.tensors.begin(), st.tensors.end());
  const std::string path = (scratch() / name).string();
  write_safetensors_tensors(path, v, st.metadata);
  return path;
}

double max_diff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

// A checkpoint in `dtype` with seeded values, under every name of `names` (name -> shape, as the
// reference's state dict has them: the DPT's layerK_rn also as layer_rn.K, one tensor twice), with
// `constructor` as its model. Returns each canonical parameter's values as stored (in `dtype`).
std::map<std::string, torch::Tensor> write_seeded_checkpoint(const Mast3rConfig& c,
                                                             const std::map<std::string, std::vector<int64_t>>& names,
                                                             io::DType dtype, const std::string& path) {
  torch::manual_seed(7);
  const auto aliases = parameter_aliases(c);
  std::map<std::string, torch::Tensor> stored;
  std::map<std::string, io::NdArray> arrays;
  for (const auto& [name, shape] : names) {
    const auto a = aliases.find(name);
    const std::string canon = a == aliases.end() ? name : a->second;
    if (!stored.count(canon)) {
      const torch::Tensor t = torch::rand(shape) * 0.1 - 0.05;
      stored[canon] = dtype == io::DType::F16 ? t.to(torch::kHalf) : dtype == io::DType::BF16 ? t.to(torch::kBFloat16) : t;
    }
    const torch::Tensor& v = stored[canon];
    io::NdArray arr(dtype, shape);
    std::memcpy(arr.bytes.data(), v.contiguous().data_ptr(), arr.bytes.size());
    arrays.emplace(name, std::move(arr));
  }
  std::vector<std::pair<std::string, io::NdArray>> ordered(std::make_move_iterator(arrays.begin()),
                                                           std::make_move_iterator(arrays.end()));
  io::write_safetensors(path, ordered, {{"model", c.constructor_string()}});
  return stored;
}
std::map<std::string, std::vector<int64_t>> spec_shapes(const Mast3rConfig& c) {
  std::map<std::string, std::vector<int64_t>> s;
  for (const ParameterSpec& p : parameter_specs(c)) s[p.name] = p.shape;
  return s;
}
}  // namespace

// The released checkpoint's mask_token is sized by the decoder (1, 1, 768) while the encoder is
// 1024 wide; the tiny fixture has one width for both, so a network whose widths differ is loaded
// here from its own checkpoint in F32, F16 and BF16: every value as stored, and it runs.
TEST(Mast3rWeights, ACheckpointWhoseEncoderAndDecoderWidthsDifferLoadsInF32F16AndBf16) {
  torch::InferenceMode guard;
  const Mast3rConfig c = parse_mast3r_config(
      "AsymmetricMASt3R(enc_depth=2, dec_depth=4, enc_embed_dim=64, dec_embed_dim=48, enc_num_heads=4, "
      "dec_num_heads=4, pos_embed='RoPE100', patch_embed_cls='PatchEmbedDust3R', img_size=(64, 64), "
      "head_type='catmlp+dpt', output_mode='pts3d+desc24', depth_mode=('exp', -inf, inf), conf_mode=('exp', 1, inf), "
      "two_confs=True, desc_conf_mode=('exp', 0, inf), landscape_only=False)",
      "feature_dim=32,last_dim=16,layer_dims=[16,32,64,128]");
  std::map<std::string, std::vector<int64_t>> names = spec_shapes(c);
  for (const auto& [alias, canon] : parameter_aliases(c)) names[alias] = names.at(canon);
  EXPECT_EQ(names.at("mask_token"), (std::vector<int64_t>{1, 1, 48}));
  const SafetensorsTensors io_pair = read_safetensors_tensors(kIo);
  for (const io::DType dtype : {io::DType::F32, io::DType::F16, io::DType::BF16}) {
    const std::string path = (scratch() / ("widths_" + io::safetensors_dtype_name(dtype) + ".safetensors")).string();
    const auto stored = write_seeded_checkpoint(c, names, dtype, path);
    const Mast3rNet net = Mast3rNet::load(path);
    ASSERT_EQ(net.parameters().size(), stored.size());
    for (const auto& [name, t] : net.parameters())
      ASSERT_EQ(max_diff(t, stored.at(name).to(torch::kFloat32)), 0.0) << name << " " << io::safetensors_dtype_name(dtype);
    const PairOutput out = net.forward(io_pair.tensors.at("img1"), io_pair.tensors.at("img2"));
    EXPECT_TRUE(torch::isfinite(out.view2.pts3d).all().item<bool>());
  }
}

// A checkpoint with every tensor name and shape of the released MASt3R checkpoint
// (tests/data/mast3r_official/layout.json), seeded BF16 values, loads at the official scale (689 M
// parameters); its configuration comes from the file.
TEST(Mast3rWeights, TheReleasedLayoutLoadsAtTheOfficialScale) {
  torch::InferenceMode guard;
  const auto layout = io::read_json(std::string(SKYREG_TEST_DATA) + "/mast3r_official/layout.json");
  const Mast3rConfig c = parse_mast3r_config(layout.at("constructor").get<std::string>());
  std::map<std::string, std::vector<int64_t>> names;
  for (const auto& [name, shape] : layout.at("tensors").items()) names[name] = shape.get<std::vector<int64_t>>();
  const std::string path = (scratch() / "released_layout_bf16.safetensors").string();
  const auto stored = write_seeded_checkpoint(c, names, io::DType::BF16, path);
  const Mast3rNet net = Mast3rNet::load(path);
  EXPECT_EQ(net.config().enc_embed_dim, 1024);
  EXPECT_EQ(net.config().dec_embed_dim, 768);
  EXPECT_NEAR(double(net.parameter_count()), 688.6e6, 2e6);
  for (const auto& [name, t] : net.parameters()) {
    if (name == "mask_token" || name == "enc_blocks.23.mlp.fc2.weight" || name == "downstream_head2.dpt.head.4.bias" ||
        name == "dec_blocks2.11.cross_attn.projq.weight") {
      EXPECT_EQ(max_diff(t, stored.at(name).to(torch::kFloat32)), 0.0) << name;
    }
  }
  EXPECT_EQ(net.parameters().size(), stored.size());
  std::error_code ec;
  fs::remove(path, ec);  // 1.4 GB
}

TEST(Mast3rWeights, BadCheckpointsGiveClearErrors) {
  const std::string missing = variant("missing.safetensors", [](auto& t, auto&) { t.erase("enc_norm.weight"); });
  EXPECT_NE(test::error_of([&] { Mast3rNet::load(missing); }).find("1 missing: enc_norm.weight"), std::string::npos);

  const std::string extra = variant("extra.safetensors", [](auto& t, auto&) { t["head.extra"] = torch::zeros({2}); });
  EXPECT_NE(test::error_of([&] { Mast3rNet::load(extra); }).find("1 unexpected: head.extra"), std::string::npos);

  const std::string shape = variant("shape.safetensors", [](auto& t, auto&) { t["dec_norm.bias"] = torch::zeros({31}); });
  EXPECT_NE(test::error_of([&] { Mast3rNet::load(shape); }).find("dec_norm.bias (31) instead of (32)"), std::string::npos);

  const std::string deeper = variant("deeper.safetensors", [](auto&, auto& m) {
    m["model"].replace(m["model"].find("enc_depth=2"), 11, "enc_depth=3");
  });
  const std::string e = test::error_of([&] { Mast3rNet::load(deeper); });
  EXPECT_NE(e.find("missing: enc_blocks.2."), std::string::npos) << e;

  const std::string unknown = variant("unknown.safetensors", [](auto&, auto& m) { m["model"] = "SuperGlue(depth=3)"; });
  EXPECT_NE(test::error_of([&] { Mast3rNet::load(unknown); }).find("unknown architecture 'SuperGlue'"), std::string::npos);

  const std::string nometa = variant("nometa.safetensors", [](auto&, auto& m) { m.clear(); });
  EXPECT_NE(test::error_of([&] { Mast3rNet::load(nometa); }).find("says no model configuration"), std::string::npos);

  const std::string nan = variant("nan.safetensors", [](auto& t, auto&) { t["enc_norm.weight"][0] = NAN; });
  EXPECT_NE(test::error_of([&] { Mast3rNet::load(nan); }).find("NaN"), std::string::npos);

  // Truncated: the header promises more bytes than the file holds.
  const fs::path cut = scratch() / "truncated.safetensors";
  fs::copy_file(kWeights, cut, fs::copy_options::overwrite_existing);
  fs::resize_file(cut, fs::file_size(cut) / 2);
  EXPECT_FALSE(test::error_of([&] { Mast3rNet::load(cut.string()); }).empty());
  EXPECT_FALSE(test::error_of([&] { describe_weights(cut.string()); }).empty());
  // Empty (an interrupted download), and converted onto itself (which would overwrite it).
  const fs::path empty = scratch() / "empty.pth";
  std::ofstream(empty.string()).close();
  EXPECT_NE(test::error_of([&] { describe_weights(empty.string()); }).find("is empty (0 bytes)"), std::string::npos);
  const fs::path self = scratch() / "self.safetensors";
  fs::copy_file(kWeights, self, fs::copy_options::overwrite_existing);
  const auto before = fs::file_size(self);
  EXPECT_NE(test::error_of([&] { convert_checkpoint(self.string(), self.string(), {}); }).find("is the checkpoint being converted"),
            std::string::npos);
  EXPECT_EQ(fs::file_size(self), before);
}

TEST(Mast3rConfigParser, RefusesMalformedStrings) {
  for (const char* bad : {"AsymmetricMASt3R(enc_depth=2", "AsymmetricMASt3R(enc_depth='two')",
                          "AsymmetricMASt3R(enc_depth=2, enc_depth=3)", "AsymmetricMASt3R(pos_embed='cosine')",
                          "AsymmetricMASt3R(enc_embed_dim=30, enc_num_heads=4)", "AsymmetricMASt3R(wings=2)",
                          "AsymmetricMASt3R(depth_mode=('exp', 0))", "AsymmetricMASt3R(output_mode='pts3d+descX')"})
    EXPECT_THROW(parse_mast3r_config(bad), Error) << bad;
  const Mast3rConfig official = preset_config("official");
  EXPECT_EQ(official.enc_depth, 24);
  EXPECT_EQ(official.dec_embed_dim, 768);
  EXPECT_EQ(official.dpt_hooks()[3], 12);
  EXPECT_NEAR(double(parameter_count(official)), 688.6e6, 2e6);  // MASt3R ViT-L/B: ~689 M parameters
}

TEST(Mast3r, SaveLoadRoundTripAndBatchesAndSizes) {
  torch::InferenceMode guard;
  const Mast3rNet net = Mast3rNet::load(kWeights);
  const SafetensorsTensors io = read_safetensors_tensors(kIo);
  const torch::Tensor a = io.tensors.at("img1"), b = io.tensors.at("img2");
  const PairOutput ref = net.forward(a, b);

  const std::string saved = (scratch() / "saved.safetensors").string();
  net.save(saved);
  const PairOutput again = Mast3rNet::load(saved).forward(a, b);
  EXPECT_EQ(max_diff(again.view2.pts3d, ref.view2.pts3d), 0.0);  // F16 values are exact in F32

  // A batch of two pairs equals the pairs one by one.
  const PairOutput two = net.forward(torch::cat({a, b}), torch::cat({b, a}));
  const PairOutput swapped = net.forward(b, a);
  EXPECT_LT(max_diff(two.view1.pts3d[0], ref.view1.pts3d[0]), 1e-5);
  EXPECT_LT(max_diff(two.view2.desc[1], swapped.view2.desc[0]), 1e-5);
  EXPECT_LT(max_diff(two.view1.conf[1], swapped.view1.conf[0]), 1e-5);

  // Portrait and larger inputs, each view its own size.
  const torch::Tensor portrait = a.transpose(2, 3).contiguous();  // (1,3,64,48)
  const torch::Tensor big = torch::nn::functional::interpolate(
      b, torch::nn::functional::InterpolateFuncOptions().size(std::vector<int64_t>{96, 128}).mode(torch::kBilinear).align_corners(false));
  const PairOutput mixed = net.forward(portrait, big);
  EXPECT_EQ(mixed.view1.pts3d.sizes(), (std::vector<int64_t>{1, 64, 48, 3}));
  EXPECT_EQ(mixed.view2.desc.sizes(), (std::vector<int64_t>{1, 96, 128, 24}));
  EXPECT_TRUE(torch::isfinite(mixed.view2.pts3d).all().item<bool>());
  EXPECT_GE(mixed.view1.conf.min().item<double>(), 1.0);       // conf: 1 + exp(x)
  EXPECT_NEAR(mixed.view2.desc.norm(2, -1).mean().item<double>(), 1.0, 1e-5);  // unit descriptors
  EXPECT_THROW(net.forward(a.slice(2, 0, 40), b), Error);  // not a multiple of 16
}

TEST(Mast3rBackbones, TorchScriptModulesFollowTheDocumentedContract) {
  // A scripted stand-in: points = the normalised colours, confidence 1 (reference) and 2 (query).
  torch::jit::Module m("Standin");
  m.define(R"(
def forward(self, img1, img2):
    return (img1.permute(0, 2, 3, 1), img1[:, 0] * 0 + 1, img2.permute(0, 2, 3, 1), img2[:, 0] * 0 + 2)
)");
  const std::string file = (scratch() / "standin.pt").string();
  m.save(file);
  register_model_backbones();
  const auto backbone = recon::make_backbone("torchscript:" + file + ",size=64");
  recon::GeoReference ref;
  ref.bgr = cv::Mat(48, 64, CV_8UC3);
  cv::randu(ref.bgr, 0, 255);
  const cv::Mat query(32, 64, CV_8UC3, cv::Scalar(255, 0, 0));  // BGR blue
  const recon::PointMaps p = backbone->predict({query, &ref, nullptr});
  ASSERT_EQ(p.ref_width, 64);
  ASSERT_EQ(p.ref_height, 48);
  const cv::Vec3b c = ref.bgr.at<cv::Vec3b>(10, 20);
  const Eigen::Vector3f& x = p.ref_points[size_t(10 * 64 + 20)];
  EXPECT_NEAR(x.x(), c[2] * 2.0 / 255 - 1, 1e-5);  // channel 0 is red
  EXPECT_NEAR(x.z(), c[0] * 2.0 / 255 - 1, 1e-5);
  EXPECT_EQ(p.ref_conf[5], 1.0f);
  EXPECT_NEAR(p.query_points[100].z(), 1.0, 1e-5);  // blue
  EXPECT_EQ(p.query_conf[100], 2.0f);
  EXPECT_THROW(recon::make_backbone("torchscript:" + (scratch() / "none.pt").string()), Error);
  EXPECT_NE(test::error_of([] { recon::make_backbone("mast3r"); }).find("--weights"), std::string::npos);
}

TEST(Mast3rBackbones, PreprocessingCropsLikeTheReference) {
  // 1920x1080 -> 512x288 (long side 512), crop to 512x288 (multiples of 16: 288 = 18 x 16).
  const NetworkImage im = prepare_image(cv::Mat(1080, 1920, CV_8UC3, cv::Scalar(0, 128, 255)), 512);
  EXPECT_EQ(im.tensor.sizes(), (std::vector<int64_t>{1, 3, 288, 512}));
  // 1000x750 -> 512x384: no crop; 500x333 -> 512x341 -> crop 512x336 (2 rows off the top).
  const NetworkImage a = prepare_image(cv::Mat(333, 500, CV_8UC3, cv::Scalar::all(0)), 512);
  EXPECT_EQ(a.tensor.size(2), 336);
  EXPECT_EQ(a.crop_y, 2);
  EXPECT_NEAR(im.tensor[0][0][5][5].item<double>(), 1.0, 1e-6);  // red 255 -> +1
  // Mapping back: a map holding its own network coordinates returns them at the original pixels.
  const torch::Tensor xs = torch::arange(512).to(torch::kFloat32).view({1, 512, 1}).expand({336, 512, 1});
  const std::vector<float> back = to_original_pixels(xs.contiguous(), a);
  const double u = 250, expected = (u + 0.5) * a.scale_x - 0.5 - a.crop_x;
  EXPECT_NEAR(back[size_t(100 * 500 + 250)], expected, 1e-4);
}

TEST(Mast3rBackbones, TheMast3rBackboneGivesItsDescriptorsOnTheImagesPixels) {
  torch::InferenceMode guard;
  const auto net = std::make_shared<const Mast3rNet>(Mast3rNet::load(kWeights));
  const auto backbone = make_mast3r_backbone(net, 64);
  recon::GeoReference ref;
  ref.bgr = cv::Mat(48, 64, CV_8UC3);
  cv::randu(ref.bgr, 0, 255);
  cv::Mat query(333, 500, CV_8UC3);  // -> 64x42, cropped to 64x32 (5 rows off the top)
  cv::randu(query, 0, 255);
  const recon::PointMaps p = backbone->predict({query, &ref, nullptr});
  const NetworkImage im = prepare_image(query, 64);
  ASSERT_EQ(p.query_desc.dim, 24);
  ASSERT_EQ(p.query_desc.width, im.tensor.size(3));
  ASSERT_EQ(p.query_desc.height, im.tensor.size(2));
  EXPECT_EQ(p.ref_desc.width, 64);
  EXPECT_EQ(p.ref_desc.height, 48);
  double norm = 0;
  for (int k = 0; k < 24; ++k) norm += double(p.query_desc.at(3, 7)[k]) * p.query_desc.at(3, 7)[k];
  EXPECT_NEAR(norm, 1.0, 1e-5);
  // Grid pixel (i, j) sits where the network's preprocessing put it: mapped back, it is (i, j).
  for (const int i : {0, 17, 63}) {
    const double u = p.query_desc.offset_x + i * p.query_desc.step_x;
    EXPECT_NEAR((u + 0.5) * im.scale_x - 0.5 - im.crop_x, i, 1e-9);
  }
  const double v = p.query_desc.offset_y + 9 * p.query_desc.step_y;
  EXPECT_NEAR((v + 0.5) * im.scale_y - 0.5 - im.crop_y, 9, 1e-9);
}
