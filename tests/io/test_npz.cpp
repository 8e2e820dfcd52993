// .npz: archives made by NumPy (stored and deflated), our writer, and hostile archives.
#include <gtest/gtest.h>

#include <filesystem>
#include <cstring>
#include <fstream>
#include <functional>

#include "skyreg/core/error.hpp"
#include "test_util.hpp"
#include "skyreg/io/npz.hpp"

using namespace skyreg::io;
namespace fs = std::filesystem;

using skyreg::test::error_of;

namespace {
std::string data(const std::string& name) { return std::string(SKYREG_TEST_DATA) + "/numpy/" + name; }
std::string tmp(const std::string& name) { return skyreg::test::temp_path("npz", name); }
std::string slurp(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}
void spit(const std::string& p, const std::string& s) { std::ofstream(p, std::ios::binary) << s; }
}  // namespace

TEST(Npz, ReadsNumpySavezAndSavezCompressed) {
  for (const char* name : {"savez.npz", "savez_compressed.npz"}) {
    NpzReader z(data(name));
    EXPECT_EQ(z.keys(), (std::vector<std::string>{"a", "mask", "k", "big"})) << name;
    const NdArray a = z.read("a");
    for (int i = 0; i < 12; ++i) EXPECT_EQ(a.data<double>()[i], i / 4.0);
    EXPECT_EQ(z.read("mask").to_f64(), (std::vector<double>{1, 0, 0, 0, 1, 0, 0, 0, 1}));
    EXPECT_FLOAT_EQ(float(z.read("k").at_f64(2)), 959.5f);
    const auto big = z.read_raster_f64("big");
    EXPECT_EQ(big.rows, 100);
    EXPECT_EQ(big.cols, 200);
    EXPECT_DOUBLE_EQ(big.data.back(), 1.0);
    EXPECT_DOUBLE_EQ(big.data[10000], 10000.0 / 19999.0);
    const auto k = z.read_raster_f64("k");  // float32 converted
    EXPECT_DOUBLE_EQ(k(0, 0), double(1286.56f));
  }
}

TEST(Npz, WriterRoundTripStoredAndDeflated) {
  for (bool compress : {false, true}) {
    const std::string p = tmp(compress ? "w_deflate.npz" : "w_store.npz");
    NpzWriter w(p, compress);
    NdArray a(DType::F32, {3, 7});
    for (size_t i = 0; i < 21; ++i) a.data<float>()[i] = float(i) * 0.5f;
    w.add("x", a);
    w.add("y_fortran", a, /*fortran_order=*/true);
    w.add("s", NdArray::scalar(2.5));
    w.close();
    NpzReader z(p);
    EXPECT_EQ(z.keys(), (std::vector<std::string>{"x", "y_fortran", "s"}));
    EXPECT_EQ(z.read("x").bytes, a.bytes);
    EXPECT_EQ(z.read("y_fortran").bytes, a.bytes);
    EXPECT_EQ(z.read("s").scalar_f64(), 2.5);
    EXPECT_FALSE(z.header("y_fortran").fortran_order == false);
  }
}

TEST(Npz, ClearErrorsForBadArchives) {
  EXPECT_NE(error_of([] { NpzReader z(tmp("does_not_exist.npz")); }).find("no such file"), std::string::npos);
  const std::string whole = slurp(data("savez_compressed.npz"));
  spit(tmp("truncated.npz"), whole.substr(0, whole.size() / 2));
  EXPECT_NE(error_of([] { NpzReader z(tmp("truncated.npz")); }).find("not a valid .npz"), std::string::npos);
  spit(tmp("text.npz"), "hello, I am not a zip file");
  EXPECT_NE(error_of([] { NpzReader z(tmp("text.npz")); }).find("text.npz"), std::string::npos);
  NpzReader ok(data("savez.npz"));
  EXPECT_NE(error_of([&] { ok.read("nope"); }).find("missing array 'nope'"), std::string::npos);
}

TEST(Npz, CorruptMemberDataIsDetectedByCrc) {
  // Flip one byte inside the stored 'big' member: the CRC check must refuse it.
  std::string bytes = slurp(data("savez.npz"));
  const size_t pos = bytes.find("big.npy");
  ASSERT_NE(pos, std::string::npos);
  bytes[pos + 2000] ^= 0x5a;
  spit(tmp("crc.npz"), bytes);
  NpzReader z(tmp("crc.npz"));
  EXPECT_NE(error_of([&] { z.read("big"); }), "");
  EXPECT_NE(error_of([&] { z.read_raster_f64("big"); }), "");
}

TEST(Npz, MemberClaimingMoreThanDeflateCanHoldIsRefused) {
  // Build a small deflated archive, then patch the central directory's uncompressed size to 4 GiB.
  const std::string p = tmp("bomb.npz");
  NpzWriter w(p, true);
  w.add("x", NdArray(DType::F64, {1000}));
  w.close();
  std::string bytes = slurp(p);
  const size_t cd = bytes.rfind(std::string("PK\x01\x02", 4));
  ASSERT_NE(cd, std::string::npos);
  const uint32_t huge = 0xF0000000u;
  std::memcpy(&bytes[cd + 24], &huge, 4);
  spit(p, bytes);
  NpzReader z(p);
  EXPECT_NE(error_of([&] { z.read("x"); }).find("zip bomb"), std::string::npos);
  EXPECT_NE(error_of([&] { z.read_raster_f64("x"); }).find("zip bomb"), std::string::npos);
}

TEST(Npz, StoredMemberClaimingMoreThanTheFileIsRefused) {
  // Stored members have equal compressed and uncompressed sizes, so the deflate-ratio bound cannot
  // catch them: the claimed size must also fit in the file.
  const std::string p = tmp("stored_claim.npz");
  NpzWriter w(p, false);
  w.add("x", NdArray(DType::F64, {100}));
  w.close();
  std::string bytes = slurp(p);
  const size_t cd = bytes.rfind(std::string("PK\x01\x02", 4));
  ASSERT_NE(cd, std::string::npos);
  const uint32_t huge = 0x7F000000u;
  std::memcpy(&bytes[cd + 20], &huge, 4);  // compressed size
  std::memcpy(&bytes[cd + 24], &huge, 4);  // uncompressed size
  spit(p, bytes);
  NpzReader z(p);
  EXPECT_NE(error_of([&] { z.read("x"); }).find("the archive is corrupt"), std::string::npos);
}

TEST(Npz, ShortVersion2HeaderIsRefused) {
  const std::string p = tmp("short_v2.npz");
  NpzWriter w(p, false);
  w.add_raw_member_for_tests("x.npy", std::string("\x93NUMPY\x02\x00\x00\x00", 10));
  w.close();
  NpzReader z(p);
  EXPECT_NE(error_of([&] { z.header("x"); }).find("too short"), std::string::npos);
}

// Two members of one name (zipfile's mode 'a' appends a corrected array after the first): numpy
// reads the last, this reader had read the first. Which was meant cannot be told: refused.
TEST(Npz, TwoArraysOfOneNameAreRefused) {
  const std::string p = tmp("dup_src.npz");
  NpzWriter w(p, false);
  w.add("lat", NdArray::scalar(1.0));
  w.add("lau", NdArray::scalar(2.0));
  w.close();
  std::string bytes = slurp(p);
  size_t at = 0, renamed = 0;
  while ((at = bytes.find("lau.npy", at)) != std::string::npos) {  // the local header and the directory
    bytes[at + 2] = 't';
    ++renamed;
  }
  ASSERT_EQ(renamed, 2u);
  spit(tmp("dup.npz"), bytes);
  EXPECT_NE(error_of([] { NpzReader z(tmp("dup.npz")); }).find("holds two arrays named 'lat'"), std::string::npos)
      << error_of([] { NpzReader z(tmp("dup.npz")); });
}

TEST(Npz, ATiffSaysWhatItIs) {
  spit(tmp("latlon.tif"), std::string("II*\0", 4) + std::string(100, '\0'));
  EXPECT_NE(error_of([] { NpzReader z(tmp("latlon.tif")); }).find("is a TIFF, not an .npz file"), std::string::npos);
}
