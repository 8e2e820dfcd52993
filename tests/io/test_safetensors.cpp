// safetensors: a file written by the reference (Python) tooling, round trips, and hostile headers.
#include <gtest/gtest.h>

#include <Eigen/Core>
#include <filesystem>
#include <functional>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>

#include "skyreg/core/error.hpp"
#include "test_util.hpp"
#include "skyreg/io/safetensors.hpp"

using namespace skyreg::io;
namespace fs = std::filesystem;

using skyreg::test::error_of;

namespace {
std::string tmp(const std::string& name) { return skyreg::test::temp_path("st", name); }
void write_raw(const std::string& p, const std::string& header, const std::string& payload) {
  std::string out(8, '\0');
  const uint64_t n = header.size();
  for (int i = 0; i < 8; ++i) out[i] = char((n >> (8 * i)) & 0xff);
  std::ofstream(p, std::ios::binary) << out << header << payload;
}
}  // namespace

TEST(Safetensors, ReadsTheFocalFixtureWrittenByPython) {
  SafetensorsReader r(std::string(SKYREG_TEST_DATA) + "/focal/focal_weiszfeld.safetensors");
  ASSERT_TRUE(r.has("case0.pts3d"));
  const TensorInfo& t = r.info("case0.pts3d");
  EXPECT_EQ(t.shape.size(), 3u);
  EXPECT_EQ(t.shape[2], 3);
  const auto cases = nlohmann::json::parse(r.metadata().at("cases"));
  EXPECT_EQ(cases.size(), r.keys().size());
  const NdArray a = r.read("case0.pts3d");
  EXPECT_EQ(a.numel(), size_t(t.shape[0] * t.shape[1] * 3));
  // Camera-frame point maps look forward: z > 0 on most pixels.
  size_t forward = 0;
  for (size_t i = 2; i < a.numel(); i += 3) forward += a.at_f64(i) > 0;
  EXPECT_GT(forward, a.numel() / 3 * 3 / 4);
}

TEST(Safetensors, RoundTripWithMetadataAndHalfFloats) {
  NdArray f32 = NdArray::from_vector(std::vector<float>{1.5f, -2.25f, 3.0f, 1e-4f}, {2, 2});
  NdArray f16(DType::F16, {3});
  NdArray bf16(DType::BF16, {2});
  const Eigen::half h[3] = {Eigen::half(0.5f), Eigen::half(-1024.0f), Eigen::half(0.1f)};
  std::memcpy(f16.bytes.data(), h, 6);
  const Eigen::bfloat16 b[2] = {Eigen::bfloat16(3.140625f), Eigen::bfloat16(-1e20f)};
  std::memcpy(bf16.bytes.data(), b, 4);
  const std::string p = tmp("rt.safetensors");
  write_safetensors(p, {{"w", f32}, {"h", f16}, {"b", bf16}}, {{"model", "Tiny(x=1)"}});
  SafetensorsReader r(p);
  EXPECT_EQ(r.keys(), (std::vector<std::string>{"w", "h", "b"}));
  EXPECT_EQ(r.metadata().at("model"), "Tiny(x=1)");
  EXPECT_EQ(r.read("w").bytes, f32.bytes);
  EXPECT_EQ(r.read("h").to_f64(), (std::vector<double>{0.5, -1024.0, double(float(Eigen::half(0.1f)))}));
  EXPECT_EQ(r.read("b").at_f64(0), 3.140625);
  EXPECT_NEAR(r.read("b").at_f64(1), -1e20, 1e18);
}

TEST(Safetensors, HostileHeadersAreRefusedBeforeAllocation) {
  const std::string p = tmp("bad.safetensors");
  write_raw(p, R"({"x":{"dtype":"F32","shape":[4],"data_offsets":[0,1600000000000]}})", std::string(16, '\0'));
  EXPECT_NE(error_of([&] { SafetensorsReader r(p); }).find("past the end"), std::string::npos);
  write_raw(p, R"({"x":{"dtype":"F32","shape":[5],"data_offsets":[0,16]}})", std::string(16, '\0'));
  EXPECT_NE(error_of([&] { SafetensorsReader r(p); }).find("needs 20 bytes"), std::string::npos);
  write_raw(p, R"({"x":{"dtype":"C64","shape":[2],"data_offsets":[0,16]}})", std::string(16, '\0'));
  EXPECT_NE(error_of([&] { SafetensorsReader r(p); }).find("dtype"), std::string::npos);
  write_raw(p, R"({"x":)", "");
  EXPECT_NE(error_of([&] { SafetensorsReader r(p); }).find("JSON"), std::string::npos);
  {  // header length larger than the file
    std::ofstream o(p, std::ios::binary);
    const uint64_t n = uint64_t(1) << 40;
    o.write(reinterpret_cast<const char*>(&n), 8);
    o << "{}";
  }
  EXPECT_NE(error_of([&] { SafetensorsReader r(p); }).find("exceeds the file"), std::string::npos);
  EXPECT_NE(error_of([&] { SafetensorsReader r(tmp("missing.safetensors")); }).find("no such file"), std::string::npos);
}
