// PyTorch checkpoints read without Python: fixtures written by Debian's python3-torch torch.save
// (tests/data/pytorch/make_fixtures.py), values checked against numpy's .npy of the same tensors.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "skyreg/core/error.hpp"
#include "skyreg/io/checkpoint.hpp"
#include "skyreg/io/npy.hpp"
#include "skyreg/io/pickle.hpp"
#include "skyreg/io/safetensors.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace skyreg;
using namespace skyreg::io;

namespace {
const std::string kDir = std::string(SKYREG_TEST_DATA) + "/pytorch/";

std::string error_of(const std::string& path) {
  return test::error_of([&] {
    const CheckpointReader r(path);
    for (const auto& k : r.keys()) (void)r.read(k);
  });
}

std::vector<uint8_t> file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), {}};
}

// Exact comparison of what the reader gives with numpy's array (bf16 was saved widened to f32).
void expect_same_values(const NdArray& got, const NdArray& want, const std::string& key) {
  ASSERT_EQ(got.shape, want.shape) << key;
  ASSERT_EQ(got.numel(), want.numel()) << key;
  for (size_t i = 0; i < got.numel(); ++i) ASSERT_EQ(got.at_f64(i), want.at_f64(i)) << key << "[" << i << "]";
}
}  // namespace

TEST(TorchCheckpoint, ReadsEveryDtypeAndLayoutTorchSaveWritesAndExecutesNothing) {
  const char* executed = "/tmp/skyreg_pickle_executed";  // what the fixture's Evil object would create
  fs::remove(executed);
  const CheckpointReader r(kDir + "released_style.pth");
  EXPECT_STREQ(r.format(), "pytorch");
  EXPECT_EQ(r.metadata().at("model"), "AsymmetricMASt3R(enc_depth=2, dec_depth=2)");  // args.model
  EXPECT_EQ(r.metadata().at("epoch"), "12");
  const std::vector<std::string> want_keys{"f32",  "f16",     "bf16",   "f64",    "i64",   "i32",
                                           "u8",   "flag",    "transposed", "head", "tail",  "strided",
                                           "scalar", "empty", "param",  "num_batches_tracked"};
  EXPECT_EQ(r.keys(), want_keys);  // state-dict order; the list entry is left out
  const std::map<std::string, DType> dtypes{{"f32", DType::F32}, {"f16", DType::F16},  {"bf16", DType::BF16},
                                            {"f64", DType::F64}, {"i64", DType::I64},  {"i32", DType::I32},
                                            {"u8", DType::U8},   {"flag", DType::Bool}};
  for (const auto& [k, t] : dtypes) EXPECT_EQ(r.info(k).dtype, t) << k;
  EXPECT_EQ(r.info("transposed").shape, (std::vector<int64_t>{4, 3}));
  EXPECT_TRUE(r.info("scalar").shape.empty());
  for (const std::string& k : r.keys()) expect_same_values(r.read(k), read_npy(kDir + "expected/" + k + ".npy"), k);
  EXPECT_FALSE(fs::exists(executed)) << "the pickle's os.system call was executed";
}

TEST(TorchCheckpoint, BigEndianFilesAndOtherStateDictPlacesReadTheSame) {
  const CheckpointReader little(kDir + "released_style.pth"), big(kDir + "big_endian.pth");
  ASSERT_EQ(big.keys(), little.keys());
  for (const std::string& k : little.keys()) {
    const NdArray a = little.read(k), b = big.read(k);
    EXPECT_EQ(a.bytes, b.bytes) << k;
  }
  const CheckpointReader bare(kDir + "bare_state_dict.pth");  // torch.save(state_dict)
  EXPECT_EQ(bare.keys(), little.keys());
  EXPECT_FALSE(bare.metadata().count("model"));
  expect_same_values(bare.read("tail"), little.read("tail"), "tail");
  const CheckpointReader sd(kDir + "state_dict_key.pth");  // {'state_dict': ..., 'args': {'model': ...}}
  EXPECT_EQ(sd.keys(), std::vector<std::string>{"w"});
  EXPECT_EQ(sd.metadata().at("model"), "AsymmetricMASt3R(enc_depth=1)");
}

TEST(TorchCheckpoint, ReadIntoFillsTheCallersBufferAndSafetensorsGoThroughTheSameReader) {
  const CheckpointReader r(kDir + "released_style.pth");
  std::vector<float> tail(8, -1.f);
  r.read_into("tail", tail.data());
  EXPECT_EQ(tail.front(), 0.0f);  // base[4] = 4 * 0.25 - 1
  EXPECT_EQ(tail.back(), 1.75f);
  // The same tensors written as safetensors read back through the mapped reader, value for value.
  const fs::path st = test::scratch_dir("checkpoint_test") / "same.safetensors";
  std::vector<std::pair<std::string, NdArray>> arrays;
  for (const std::string& k : r.keys()) arrays.emplace_back(k, r.read(k));
  write_safetensors(st.string(), arrays, {{"model", "X(y=1)"}});
  const CheckpointReader m(st.string());
  EXPECT_STREQ(m.format(), "safetensors");
  EXPECT_EQ(m.metadata().at("model"), "X(y=1)");
  for (const std::string& k : r.keys()) EXPECT_EQ(m.read(k).bytes, r.read(k).bytes) << k;
}

TEST(TorchCheckpoint, BadCheckpointsGiveOneClearLine) {
  EXPECT_NE(error_of(kDir + "legacy.pth").find("legacy format (before PyTorch 1.6)"), std::string::npos);
  EXPECT_NE(error_of(kDir + "pickled_module.pth").find("pickled torch.nn.modules.linear.Linear object"),
            std::string::npos);
  EXPECT_NE(error_of(kDir + "complex.pth").find("tensor 'c' stored as torch.ComplexFloatStorage"), std::string::npos);
  EXPECT_NE(error_of(kDir + "overreach.pth").find("tensor 'w' reaches element 9 of a storage of 6"),
            std::string::npos);
  const fs::path dir = test::scratch_dir("checkpoint_test");
  EXPECT_NE(error_of(kDir + "arrays.npz").find("without data.pkl"), std::string::npos);  // a zip, no checkpoint
  // Cut anywhere, the file gives an error, never a crash.
  const std::vector<uint8_t> whole = file_bytes(kDir + "released_style.pth");
  for (const size_t keep : {size_t(10), whole.size() / 3, whole.size() / 2, whole.size() - 30}) {
    const fs::path cut = dir / ("cut_" + std::to_string(keep) + ".pth");
    std::ofstream(cut, std::ios::binary).write(reinterpret_cast<const char*>(whole.data()), std::streamsize(keep));
    EXPECT_FALSE(error_of(cut.string()).empty()) << keep;
  }
  EXPECT_NE(error_of((dir / "none.pth").string()).find("no such file"), std::string::npos);
}

TEST(Pickle, EveryProtocolGivesTheSameValues) {
  for (int proto = 0; proto <= 5; ++proto) {
    SCOPED_TRACE("protocol " + std::to_string(proto));
    const std::vector<uint8_t> bytes = file_bytes(kDir + "pickles/protocol" + std::to_string(proto) + ".pkl");
    const pickle::Document doc = pickle::parse(bytes.data(), bytes.size());
    const pickle::Value& root = doc.root();
    ASSERT_EQ(root.kind, pickle::Kind::Dict);
    EXPECT_EQ(pickle::repr(*root.get("a")), "[1, 2.5, 'x', None, True, -2147483648]");
    // bytes before protocol 3 are a recorded call _codecs.encode(text, 'latin1')
    EXPECT_EQ(pickle::repr(*root.get("b")),
              std::string(proto < 3 ? "(_codecs.encode('by', 'latin1')" : "(b<2 bytes>") + ", -7, <big int>, 1e-300)");
    // argparse.Namespace: NEWOBJ from protocol 2, copyreg._reconstructor before; its fields are the state.
    const pickle::Value* ns = root.get("n");
    ASSERT_TRUE(ns && ns->kind == pickle::Kind::Object && ns->state);
    ASSERT_TRUE(ns->state->get("model"));
    EXPECT_EQ(ns->state->get("model")->text, "M(x=1)");
    // A list holding itself renders, bounded.
    EXPECT_LT(pickle::repr(*root.get("loop")).size(), 250u);
    const pickle::Value* od = root.get("o");  // OrderedDict: a call recorded with its items
    ASSERT_TRUE(od && od->get("k"));
    EXPECT_EQ(od->get("k")->integer, 1);
  }
}

TEST(Pickle, HostileInputIsRefusedWithItsOffset) {
  auto error_of_bytes = [](const std::string& s) {
    return test::error_of([&] { (void)pickle::parse(reinterpret_cast<const uint8_t*>(s.data()), s.size()); });
  };
  EXPECT_NE(error_of_bytes("\x80\x02X\xff\xff\xff\x7f").find("past the end"), std::string::npos);  // huge length
  EXPECT_NE(error_of_bytes("\x80\x02h\x05.").find("memo entry 5 was never stored"), std::string::npos);
  EXPECT_NE(error_of_bytes("\x80\x02" "a.").find("empty stack"), std::string::npos);
  EXPECT_NE(error_of_bytes("\x80\x02\x82\x01.").find("extension codes"), std::string::npos);
  EXPECT_NE(error_of_bytes("\x80\x02\xfe").find("unknown opcode 0xfe at byte 2"), std::string::npos);
  EXPECT_NE(error_of_bytes("\x80\x09").find("protocol 9"), std::string::npos);
  EXPECT_NE(error_of_bytes(std::string(20000, '(')).find("nesting deeper"), std::string::npos);
  EXPECT_NE(error_of_bytes("\x80\x02]q\x00").find("truncated"), std::string::npos);  // no STOP
  pickle::Limits few;
  few.max_values = 10;
  const std::string many = "\x80\x02(" + std::string(40, 'N') + "l.";
  EXPECT_NE(test::error_of([&] { (void)pickle::parse(reinterpret_cast<const uint8_t*>(many.data()), many.size(), few); })
                .find("more than 10 values"),
            std::string::npos);
}
