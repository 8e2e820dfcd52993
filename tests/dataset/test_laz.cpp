// LAZ decoding against LASzip itself: every fixture in tests/data/lidar/laz is a LAS file and its LAZ
// made by LASzip 3.5's own compressor (tests/data/lidar/laz/README.md); the decoded points must equal
// the LAS file's bit for bit. Damaged files give one clear error.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <random>

#include "skyreg/core/error.hpp"
#include "skyreg/dataset/las.hpp"
#include "test_util.hpp"

using namespace skyreg::dataset;
using skyreg::test::error_of;
using skyreg::test::put_u16;
using skyreg::test::put_u32;
using skyreg::test::put_u64;
using skyreg::test::error_under_memory_limit;

namespace {

std::string laz_dir() {
  if (const char* d = std::getenv("SKYREG_LAZ_FIXTURES")) return d;  // for checking other files by hand
  return std::string(SKYREG_TEST_DATA) + "/lidar/laz";
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

std::string file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

LasFile read_bytes(const std::string& b, const std::string& name = "mem.laz") {
  return read_las(reinterpret_cast<const uint8_t*>(b.data()), b.size(), name);
}

bool same_point(const LasPoint& a, const LasPoint& b) {
  return a.x == b.x && a.y == b.y && a.z == b.z && a.intensity == b.intensity && a.return_number == b.return_number &&
         a.number_of_returns == b.number_of_returns && a.classification == b.classification && a.flags == b.flags &&
         a.scanner_channel == b.scanner_channel && a.scan_direction == b.scan_direction &&
         a.edge_of_flight_line == b.edge_of_flight_line && a.scan_angle == b.scan_angle && a.user_data == b.user_data &&
         a.point_source_id == b.point_source_id &&
         std::memcmp(&a.gps_time, &b.gps_time, sizeof(double)) == 0 && a.red == b.red && a.green == b.green &&
         a.blue == b.blue && a.nir == b.nir;
}

// The LAS a fixture was made from: NAME.las, also for NAME_v4.laz (the same points as item version 4)
// and NAME_compat.laz (LASzip's compatibility mode).
std::string las_of(const std::filesystem::path& laz) {
  std::string stem = laz.stem().string();
  for (const std::string suffix : {"_v4", "_compat"})
    if (stem.size() > suffix.size() && stem.compare(stem.size() - suffix.size(), suffix.size(), suffix) == 0)
      stem.resize(stem.size() - suffix.size());
  return (laz.parent_path() / (stem + ".las")).string();
}

void expect_same_as_las(const std::string& lz, const std::string& las) {
  SCOPED_TRACE(lz);
  const LasFile a = read_las(las);
  const LasFile b = read_las(lz);
  EXPECT_FALSE(a.header.compressed);
  EXPECT_TRUE(b.header.compressed);
  EXPECT_TRUE(contains(b.header.compression, "LASzip")) << b.header.compression;
  EXPECT_EQ(b.header.point_format, a.header.point_format);
  EXPECT_EQ(b.header.record_length, a.header.record_length);
  EXPECT_EQ(b.crs.horizontal, a.crs.horizontal);
  ASSERT_EQ(b.points.size(), a.points.size());
  size_t differ = 0, first = SIZE_MAX;
  for (size_t i = 0; i < a.points.size(); ++i)
    if (!same_point(a.points[i], b.points[i])) {
      ++differ;
      first = std::min(first, i);
    }
  EXPECT_EQ(differ, 0u) << "first differing point " << first;
}

std::string fixture(const std::string& name) { return laz_dir() + "/" + name; }

uint32_t get_u32(const std::string& b, size_t at) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = v << 8 | uint8_t(b[at + size_t(i)]);
  return v;
}
uint64_t get_u64(const std::string& b, size_t at) { return uint64_t(get_u32(b, at)) | uint64_t(get_u32(b, at + 4)) << 32; }

std::string read_error(const std::string& b) {
  return error_of([&] {
    LasReader r(reinterpret_cast<const uint8_t*>(b.data()), b.size(), "mem.laz");
    std::vector<LasPoint> chunk;
    while (r.read(chunk, 1000)) {
    }
  });
}

// Where the LASzip VLR's payload starts (the VLR list starts at the header's end).
size_t laszip_payload(const std::string& b) {
  size_t pos = uint8_t(b[94]) | size_t(uint8_t(b[95])) << 8;
  for (uint32_t i = 0, n = get_u32(b, 100); i < n; ++i) {
    const size_t len = uint8_t(b[pos + 20]) | size_t(uint8_t(b[pos + 21])) << 8;
    if (b.compare(pos + 2, 14, "laszip encoded") == 0) return pos + 54;
    pos += 54 + len;
  }
  return 0;
}

}  // namespace

TEST(Laz, EveryFixtureDecodesToItsLasBitForBit) {
  size_t n = 0;
  for (const auto& e : std::filesystem::directory_iterator(laz_dir()))
    if (e.path().extension() == ".laz") {
      expect_same_as_las(e.path().string(), las_of(e.path()));
      ++n;
    }
  EXPECT_GE(n, 19u);
  expect_same_as_las(std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock.laz",
                     std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock.las");
  const LasReader hay(std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock.laz");
  EXPECT_EQ(hay.header().compression, "LASzip 3.5r0, pointwise, chunks of 5000 points (POINT10 v2)");
  EXPECT_EQ(hay.crs().horizontal, "EPSG:3645");
  EXPECT_EQ(hay.crs().vertical_epsg, 5703);
}

TEST(Laz, CompatibilityModeIsReadAsTheLas14PointsItHolds) {
  // LASzip's compatibility mode stores format 8 as LAS 1.2 format 3 with seven extra bytes.
  const LasReader r(fixture("f8_compat.laz"));
  EXPECT_EQ(r.header().compatibility, "LASzip compatibility mode: LAS 1.4 format 8 stored as LAS 1.2 format 3, read as 1.4");
  EXPECT_EQ(r.header().version_minor, 4);
  EXPECT_EQ(r.header().point_format, 8);
  EXPECT_EQ(r.header().record_length, 38);
  const LasFile f = read_las(fixture("f8_compat.laz"));
  size_t high_class = 0, many_returns = 0, channels = 0;
  for (const LasPoint& p : f.points) {
    high_class += p.classification > 31;
    many_returns += p.number_of_returns > 7;
    channels += p.scanner_channel > 0;
  }
  EXPECT_GT(high_class + many_returns, 0u);  // what format 3 cannot hold, back (the LAS comparison checks each)
  EXPECT_GT(channels, 0u);
  // One of its 1.4 fields missing from the extra bytes: read as stored, as LASzip does, and said.
  std::string b = file_bytes(fixture("f6_compat.laz"));
  const size_t at = b.find("LAS 1.4 classification");
  ASSERT_NE(at, std::string::npos);
  b[at + 9] = 'X';
  const LasFile stored = read_bytes(b);
  EXPECT_EQ(stored.header.compatibility, "a LASzip compatibility-mode record (lascompatible) without its \"LAS 1.4 "
                                         "classification\" extra bytes: read as stored, LAS 1.2 format 1");
  EXPECT_EQ(stored.header.point_format, 1);
  // A field of another type than LASzip gives it would be read past (the scan angle as 1 byte): refused.
  b = file_bytes(fixture("f6_compat.laz"));
  const size_t angle = b.find("LAS 1.4 scan angle");
  ASSERT_NE(angle, std::string::npos);
  b[angle - 2] = 1;  // the descriptor's data type, two bytes before its name
  EXPECT_TRUE(contains(read_error(b), "is in LASzip's compatibility mode (LAS 1.4 points stored as LAS 1.2 format 1) but "
                                      "its extra bytes give \"LAS 1.4 scan angle\" data type 1, not LASzip's 4"))
      << read_error(b);
  b[angle - 2] = 31;
  EXPECT_TRUE(contains(read_error(b), "an attribute of reserved data type 31")) << read_error(b);
}

TEST(Laz, StreamingInPiecesAcrossChunksEqualsTheWholeRead) {
  for (const char* name : {"f6_varchunk.laz", "f3_extra.laz", "f7_extra_v4.laz"}) {
    SCOPED_TRACE(name);
    const LasFile all = read_las(fixture(name));
    LasReader r(fixture(name));
    std::vector<LasPoint> got, chunk;
    for (int pass = 0; pass < 2; ++pass) {  // again after rewind
      got.clear();
      while (r.read(chunk, 333)) got.insert(got.end(), chunk.begin(), chunk.end());
      ASSERT_EQ(got.size(), all.points.size());
      for (size_t i = 0; i < got.size(); ++i) ASSERT_TRUE(same_point(got[i], all.points[i])) << i;
      r.rewind();
    }
  }
}

TEST(Laz, AChunkTableOffsetAtTheFilesEndIsFollowed) {
  // A writer that cannot seek back (to a pipe) stores -1 before the points and the table's offset in
  // the file's last 8 bytes.
  std::string b = file_bytes(fixture("f6.laz"));
  const size_t points_at = get_u32(b, 96);
  const uint64_t table = get_u64(b, points_at);
  put_u64(b, points_at, ~uint64_t(0));
  b += std::string(8, '\0');
  put_u64(b, b.size() - 8, table);
  const LasFile f = read_bytes(b);
  const LasFile las = read_las(fixture("f6.las"));
  ASSERT_EQ(f.points.size(), las.points.size());
  for (size_t i = 0; i < f.points.size(); ++i) ASSERT_TRUE(same_point(f.points[i], las.points[i])) << i;
}

TEST(LazHostile, DamagedFilesGiveOneClearError) {
  const std::string good = file_bytes(fixture("f7_extra.laz"));
  const size_t points_at = get_u32(good, 96);
  const uint64_t table = get_u64(good, points_at);
  ASSERT_GT(table, points_at);
  ASSERT_LT(table, good.size());
  // Truncated: inside the last chunk, at the chunk table, and at its last byte.
  for (size_t len : {size_t(table - 100), size_t(table), good.size() - 1}) {
    const std::string e = read_error(good.substr(0, len));
    EXPECT_TRUE(contains(e, "mem.laz: ")) << e;
    EXPECT_TRUE(contains(e, "LAZ") || contains(e, "truncated")) << e;
  }
  std::string b = good;
  put_u64(b, points_at, good.size() + 10);
  EXPECT_TRUE(contains(read_error(b), "the LAZ chunk table is missing")) << read_error(b);
  b = good;  // the compressed bit without the LASzip record
  const size_t vlr = laszip_payload(good);
  ASSERT_GT(vlr, 0u);
  b.replace(vlr - 54 + 2, 14, "laszip_encoded");
  EXPECT_TRUE(contains(read_error(b), "is marked compressed (LAZ) but has no LASzip record")) << read_error(b);
  b = good;  // items that do not make up the format
  put_u16(b, vlr + 34 + 6, 12);  // RGB14 -> RGBNIR14
  EXPECT_TRUE(contains(read_error(b), "do not make up point format 7's 39-byte records")) << read_error(b);
  b = good;  // LASzip 1.x's unchunked compressor, and an old item version
  put_u16(b, vlr, 1);
  EXPECT_TRUE(contains(read_error(b), "LASzip 1.x (unchunked")) << read_error(b);
  b = good;
  put_u16(b, vlr, 2);
  EXPECT_TRUE(contains(read_error(b), "LAZ with pointwise chunks for point format 7")) << read_error(b);
  b = good;
  put_u16(b, vlr + 34 + 4, 1);
  EXPECT_TRUE(contains(read_error(b), "POINT14 version 1 is not one skyreg reads")) << read_error(b);
  b = good;  // waveform formats
  b[104] = char(0x80 | 9);
  EXPECT_TRUE(contains(read_error(b), "point record length 39 is shorter than point data format 9's 59")) << read_error(b);
  put_u16(b, 105, 59);
  EXPECT_TRUE(contains(read_error(b), "LAZ point format 9 has waveform packets, which skyreg does not read"))
      << read_error(b);
}

TEST(LazHostile, HugeCountsAreRefusedBeforeAllocating) {
  // A header claiming 2^50 points with chunks of 1000 would need 10^12 chunk entries.
  std::string b = file_bytes(fixture("f6.laz"));
  put_u64(b, 247, uint64_t(1) << 50);
  const std::string e = read_error(b);
  EXPECT_TRUE(contains(e, "the LAZ chunk table lists 3 chunks for 1125899906842624 points")) << e;
  // Variable chunks: a table claiming 4 billion chunks in a 25 kB file.
  b = file_bytes(fixture("f6_varchunk.laz"));
  put_u64(b, 247, uint64_t(1) << 50);
  const uint64_t table = get_u64(b, get_u32(b, 96));
  for (int i = 0; i < 4; ++i) b[size_t(table) + 4 + size_t(i)] = char(0xF0 | (i ? 0xFF : 0));
  const std::string v = error_under_memory_limit([&] { LasReader(reinterpret_cast<const uint8_t*>(b.data()), b.size(), "mem.laz"); });
  EXPECT_TRUE(contains(v, "Error: mem.laz: the LAZ chunk table lists 4294967280 chunks for 1125899906842624 points")) << v;
  // One chunk said to hold 4 billion points (a 38 kB file): records are decoded as they are read, and
  // the coder running past the chunk's bytes says it is damaged, before 120 GB of records are made.
  b = file_bytes(fixture("potree_lion_r.laz"));
  put_u32(b, 107, 0xFFFFFFF0u);
  put_u32(b, laszip_payload(b) + 12, 0xFFFFFFF0u);
  const std::string one = error_under_memory_limit([&] {
    LasReader r(reinterpret_cast<const uint8_t*>(b.data()), b.size(), "mem.laz");
    std::vector<LasPoint> chunk;
    while (r.read(chunk)) {
    }
  });
  EXPECT_TRUE(contains(one, "mem.laz: LAZ chunk 1 of 1 is damaged (its coded points run past its end)")) << one;
}

TEST(LazHostile, RandomCorruptionNeverCrashes) {
  std::mt19937_64 rng(7);
  for (const char* name : {"f3_extra.laz", "f7_extra.laz", "f8_v4.laz", "f6_varchunk.laz"}) {
    const std::string good = file_bytes(fixture(name));
    const size_t points_at = get_u32(good, 96);
    for (int trial = 0; trial < 150; ++trial) {
      std::string b = good;
      for (int k = 0, flips = 1 + int(rng() % 3); k < flips; ++k)
        b[points_at + rng() % (b.size() - points_at)] = char(rng());
      try {
        const LasFile f = read_bytes(b);
        EXPECT_EQ(f.points.size(), 2500u);
      } catch (const skyreg::Error& e) {
        EXPECT_TRUE(contains(e.what(), "mem.laz: ")) << e.what();
      }
    }
  }
}
