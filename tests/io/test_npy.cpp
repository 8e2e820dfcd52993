// .npy: files written by NumPy, round trips, and refusal of malformed headers.
#include <gtest/gtest.h>

#include <cstring>

#include "skyreg/core/error.hpp"
#include "skyreg/io/npy.hpp"

using namespace skyreg::io;

static std::string data(const std::string& name) { return std::string(SKYREG_TEST_DATA) + "/numpy/" + name; }

TEST(Npy, ReadsNumpyFiles) {
  const NdArray f8 = read_npy(data("f8_c.npy"));
  EXPECT_EQ(f8.dtype, DType::F64);
  EXPECT_EQ(f8.shape, (std::vector<int64_t>{3, 4}));
  for (int i = 0; i < 12; ++i) EXPECT_EQ(f8.data<double>()[i], i / 4.0);

  const NdArray f4 = read_npy(data("f4_fortran.npy"));  // Fortran order comes back as C order
  EXPECT_EQ(f4.shape, (std::vector<int64_t>{2, 3, 4}));
  for (int i = 0; i < 24; ++i) EXPECT_EQ(f4.data<float>()[i], float(i - 5));

  const NdArray be = read_npy(data("i4_big_endian.npy"));
  for (int i = 0; i < 6; ++i) EXPECT_EQ(be.data<int32_t>()[i], -1000 * i);

  const NdArray b = read_npy(data("b1.npy"));
  EXPECT_EQ(b.dtype, DType::Bool);
  const std::vector<double> bv = b.to_f64();
  EXPECT_EQ(bv, (std::vector<double>{1, 0, 1, 0, 0, 1}));

  EXPECT_EQ(read_npy(data("u2.npy")).to_f64(), (std::vector<double>{0, 1000, 2000, 3000, 4000}));
  const NdArray i8 = read_npy(data("i8.npy"));
  EXPECT_EQ(i8.data<int64_t>()[0], -(int64_t(1) << 40));
  EXPECT_EQ(read_npy(data("f2.npy")).to_f64(), (std::vector<double>{0.5, -2.0, 65504.0, 0.0010004043579101562}));
  const NdArray s = read_npy(data("scalar.npy"));
  EXPECT_TRUE(s.shape.empty());
  EXPECT_EQ(s.scalar_f64(), 6371008.8);
  EXPECT_EQ(read_npy(data("v2_header.npy")).to_f64(), (std::vector<double>{0, 1, 2, 3}));
}

TEST(Npy, RoundTripEveryDtypeAndOrder) {
  const DType types[] = {DType::Bool, DType::I8, DType::I16, DType::I32, DType::I64, DType::U8,
                         DType::U16,  DType::U32, DType::U64, DType::F16, DType::F32, DType::F64};
  for (DType t : types) {
    for (bool fortran : {false, true}) {
      NdArray a(t, {2, 3, 5});
      for (size_t i = 0; i < a.bytes.size(); ++i) a.bytes[i] = uint8_t(i * 37 + 11);
      if (t == DType::Bool)
        for (auto& x : a.bytes) x &= 1;
      const auto bytes = serialize_npy(a, fortran);
      EXPECT_EQ((bytes[8] | bytes[9] << 8) + 10, 128) << "header padded to 64 bytes";
      const NdArray b = parse_npy(bytes.data(), bytes.size());
      EXPECT_EQ(b.dtype, t);
      EXPECT_EQ(b.shape, a.shape);
      EXPECT_EQ(b.bytes, a.bytes) << dtype_name(t) << (fortran ? " fortran" : " C");
    }
  }
}

TEST(Npy, RefusesMalformedHeaders) {
  NdArray a(DType::F64, {4});
  std::vector<uint8_t> good = serialize_npy(a);
  auto mutate = [&](const std::string& from, const std::string& to) {
    std::string s(good.begin(), good.end());
    s.replace(s.find(from), from.size(), to);
    return std::vector<uint8_t>(s.begin(), s.end());
  };
  auto refused = [](const std::vector<uint8_t>& b, const char* what) {
    try {
      parse_npy(b.data(), b.size());
      ADD_FAILURE() << "accepted: " << what;
    } catch (const skyreg::Error& e) {
      EXPECT_GT(std::strlen(e.what()), 5u);
    }
  };
  refused(mutate("NUMPY", "NUMPX"), "bad magic");
  refused(mutate("<f8", "<c8"), "complex dtype");
  refused(mutate("<f8", "O"), "object dtype");
  refused(mutate("(4,)", "(-4,)"), "negative dim");
  refused(mutate("(4,)", "(99999999999999999,)"), "huge dim");
  refused(mutate("'shape'", "'shap3'"), "unknown key");
  refused(mutate("False", "Maybe"), "bad bool");
  refused(std::vector<uint8_t>(good.begin(), good.end() - 1), "truncated data");
  refused(std::vector<uint8_t>(good.begin(), good.begin() + 40), "truncated header");
  // A shape whose byte count overflows size_t.
  refused(mutate("(4,)", "(4294967296, 4294967296, 16)"), "overflow");
}
