// LAS reader/writer: exact round trips of every point format, the real Haystack Rock file's known
// header and CRS, state-plane feet against PROJ's cs2cs, and hostile files refused with clear errors.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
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
using skyreg::test::temp_path;

namespace {

const std::string kHaystack = std::string(SKYREG_TEST_DATA) + "/lidar/Haystack_Rock.las";

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

std::string file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_bytes(const std::string& path, const std::string& b) { std::ofstream(path, std::ios::binary) << b; }

LasFile read_bytes(const std::string& b, const std::string& name = "mem.las") {
  return read_las(reinterpret_cast<const uint8_t*>(b.data()), b.size(), name);
}

std::string read_error(const std::string& b) { return error_of([&] { (void)read_bytes(b); }); }

uint16_t get_u16_at(const std::string& b, size_t at) { return uint16_t(uint8_t(b[at]) | (uint8_t(b[at + 1]) << 8)); }

// Every field present in `format`, random but within what the format can hold; the rest stay 0.
// Coordinates lie on the quantisation grid, so they must come back bit for bit.
LasPoint random_point(std::mt19937_64& rng, int format, const Eigen::Vector3d& scale, const Eigen::Vector3d& offset) {
  auto u = [&](long lo, long hi) { return std::uniform_int_distribution<long>(lo, hi)(rng); };
  auto uf = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  const bool legacy = format < 6;
  LasPoint p;
  p.x = offset.x() + double(u(-2000000000, 2000000000)) * scale.x();
  p.y = offset.y() + double(u(-2000000000, 2000000000)) * scale.y();
  p.z = offset.z() + double(u(-100000, 100000)) * scale.z();
  p.intensity = uint16_t(u(0, 65535));
  p.return_number = uint8_t(u(0, legacy ? 7 : 15));
  p.number_of_returns = uint8_t(u(0, legacy ? 7 : 15));
  p.classification = uint8_t(u(0, legacy ? 31 : 255));
  p.flags = uint8_t(u(0, legacy ? 7 : 15));
  p.scanner_channel = legacy ? 0 : uint8_t(u(0, 3));
  p.scan_direction = u(0, 1);
  p.edge_of_flight_line = u(0, 1);
  p.scan_angle = int16_t(legacy ? u(-90, 90) : u(-30000, 30000));
  p.user_data = uint8_t(u(0, 255));
  p.point_source_id = uint16_t(u(0, 65535));
  if (las_has_gps_time(format)) p.gps_time = uf(-1e9, 1e9);
  if (las_has_rgb(format)) {
    p.red = uint16_t(u(0, 65535));
    p.green = uint16_t(u(0, 65535));
    p.blue = uint16_t(u(0, 65535));
  }
  if (las_has_nir(format)) p.nir = uint16_t(u(0, 65535));
  if (las_has_wave_packet(format)) {
    p.wave.descriptor_index = uint8_t(u(0, 255));
    p.wave.byte_offset = rng();
    p.wave.size_bytes = uint32_t(rng());
    p.wave.return_location = float(uf(-1e4, 1e4));
    p.wave.dx = float(uf(-1, 1));
    p.wave.dy = float(uf(-1, 1));
    p.wave.dz = float(uf(-1, 1));
  }
  return p;
}

void expect_same(const LasPoint& a, const LasPoint& b, const std::string& where) {
  EXPECT_EQ(a.x, b.x) << where;
  EXPECT_EQ(a.y, b.y) << where;
  EXPECT_EQ(a.z, b.z) << where;
  EXPECT_EQ(a.intensity, b.intensity) << where;
  EXPECT_EQ(a.return_number, b.return_number) << where;
  EXPECT_EQ(a.number_of_returns, b.number_of_returns) << where;
  EXPECT_EQ(a.classification, b.classification) << where;
  EXPECT_EQ(a.flags, b.flags) << where;
  EXPECT_EQ(a.scanner_channel, b.scanner_channel) << where;
  EXPECT_EQ(a.scan_direction, b.scan_direction) << where;
  EXPECT_EQ(a.edge_of_flight_line, b.edge_of_flight_line) << where;
  EXPECT_EQ(a.scan_angle, b.scan_angle) << where;
  EXPECT_EQ(a.user_data, b.user_data) << where;
  EXPECT_EQ(a.point_source_id, b.point_source_id) << where;
  EXPECT_EQ(a.gps_time, b.gps_time) << where;
  EXPECT_EQ(a.red, b.red) << where;
  EXPECT_EQ(a.green, b.green) << where;
  EXPECT_EQ(a.blue, b.blue) << where;
  EXPECT_EQ(a.nir, b.nir) << where;
  EXPECT_TRUE(a.wave == b.wave) << where;
}

// A small valid file to break in the hostile tests: LAS 1.2, format 1, a GeoKey VLR, 10 points.
std::string small_las(int minor = 2, int format = 1) {
  std::mt19937_64 rng(7);
  std::vector<LasPoint> pts;
  for (int i = 0; i < 10; ++i) pts.push_back(random_point(rng, format, Eigen::Vector3d::Constant(0.01), {500000, 4e6, 0}));
  LasWriteOptions o;
  o.version_minor = minor;
  o.point_format = format;
  o.scale = Eigen::Vector3d::Constant(0.01);
  o.auto_offset = false;
  o.offset = {500000, 4e6, 0};
  o.crs = "EPSG:32616";
  return las_bytes(pts, o);
}


double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

bool have_cs2cs() { return std::system("command -v cs2cs >/dev/null 2>&1") == 0; }

// (lat, lon) of each (x, y) by `cs2cs -f %.12f SRC EPSG:4326`.
std::vector<std::pair<double, double>> cs2cs(const std::string& src, const std::vector<std::pair<double, double>>& xy) {
  const std::string in = temp_path("las", "cs2cs_in.txt");
  {
    std::ofstream f(in);
    f.precision(17);
    for (const auto& [x, y] : xy) f << x << " " << y << " 0\n";
  }
  const std::string cmd = "cs2cs -f %.12f " + src + " EPSG:4326 < " + in;
  FILE* p = popen(cmd.c_str(), "r");
  std::vector<std::pair<double, double>> out;
  if (!p) return out;
  char line[256];
  while (std::fgets(line, sizeof line, p)) {
    double lat, lon;
    if (std::sscanf(line, "%lf %lf", &lat, &lon) == 2) out.emplace_back(lat, lon);
  }
  pclose(p);
  return out;
}

}  // namespace

TEST(Las, FormatTables) {
  const int lengths[11] = {20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67};
  for (int f = 0; f <= 10; ++f) EXPECT_EQ(las_record_min_length(f), lengths[f]) << f;
  EXPECT_EQ(las_record_min_length(11), -1);
  EXPECT_FALSE(las_has_gps_time(0));
  EXPECT_FALSE(las_has_gps_time(2));
  EXPECT_TRUE(las_has_gps_time(6));
  EXPECT_TRUE(las_has_rgb(3));
  EXPECT_FALSE(las_has_rgb(9));
  EXPECT_TRUE(las_has_nir(10));
  EXPECT_TRUE(las_has_wave_packet(4));
  EXPECT_FALSE(las_has_wave_packet(8));
  LasPoint p;
  p.scan_angle = -5000;
  EXPECT_DOUBLE_EQ(las_scan_angle_deg(p, 6), -30.0);
  p.scan_angle = 12;
  EXPECT_DOUBLE_EQ(las_scan_angle_deg(p, 1), 12.0);
}

TEST(Las, RoundTripEveryFormatAndVersionExactly) {
  const Eigen::Vector3d scale(0.001, 0.002, 0.0005), offset(447000, 4633000, -12.5);
  for (int minor : {2, 3, 4}) {
    for (int f = 0; f <= 10; ++f) {
      if ((minor == 2 && f > 3) || (minor == 3 && f > 5)) continue;
      for (int extra : {0, 5}) {
        const std::string where = "LAS 1." + std::to_string(minor) + " format " + std::to_string(f) + " extra " +
                                  std::to_string(extra);
        std::mt19937_64 rng(uint64_t(100 * minor + 10 * f + extra));
        std::vector<LasPoint> pts;
        for (int i = 0; i < 300; ++i) pts.push_back(random_point(rng, f, scale, offset));
        LasWriteOptions o;
        o.version_minor = minor;
        o.point_format = f;
        o.scale = scale;
        o.auto_offset = false;
        o.offset = offset;
        o.crs = "EPSG:32616";
        o.extra_bytes = extra;
        const std::string path = temp_path("las", "rt_" + std::to_string(minor) + "_" + std::to_string(f) + ".las");
        write_las(path, pts, o);
        const LasFile r = read_las(path);
        const LasHeader& h = r.header;
        EXPECT_EQ(h.version_major, 1) << where;
        EXPECT_EQ(h.version_minor, minor) << where;
        EXPECT_EQ(h.point_format, f) << where;
        EXPECT_EQ(h.record_length, las_record_min_length(f) + extra) << where;
        EXPECT_EQ(h.point_count, pts.size()) << where;
        EXPECT_EQ(h.legacy_point_count, f < 6 ? pts.size() : 0u) << where;  // LAS 1.4: 0 for formats 6-10
        EXPECT_EQ(h.point_count_64, minor >= 4 ? pts.size() : 0u) << where;
        EXPECT_EQ(h.scale, scale) << where;
        EXPECT_EQ(h.offset, offset) << where;
        EXPECT_EQ(h.system_id, "skyreg") << where;
        EXPECT_EQ(h.header_size, minor == 4 ? 375 : minor == 3 ? 235 : 227) << where;
        EXPECT_EQ(bool(h.global_encoding & LasHeader::kWkt), minor == 4) << where;
        EXPECT_EQ(r.crs.horizontal, "EPSG:32616") << where;
        EXPECT_EQ(r.crs.source, minor == 4 ? "wkt" : "geotiff") << where;
        EXPECT_EQ(r.crs.linear_unit_m, 1.0) << where;
        ASSERT_EQ(r.points.size(), pts.size()) << where;
        Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
        std::array<uint64_t, 15> by_return{};
        for (size_t i = 0; i < pts.size(); ++i) {
          expect_same(r.points[i], pts[i], where + " point " + std::to_string(i));
          lo = lo.cwiseMin(Eigen::Vector3d(pts[i].x, pts[i].y, pts[i].z));
          hi = hi.cwiseMax(Eigen::Vector3d(pts[i].x, pts[i].y, pts[i].z));
          if (pts[i].return_number >= 1) ++by_return[pts[i].return_number - 1u];
        }
        EXPECT_EQ(h.min, lo) << where;
        EXPECT_EQ(h.max, hi) << where;
        for (size_t k = 0; k < (minor >= 4 ? 15u : 5u); ++k)
          EXPECT_EQ(h.points_by_return[k], (f >= 6 && minor < 4) ? 0u : by_return[k]) << where << " return " << k + 1;
        // The writer is deterministic and the memory reader agrees with the file reader.
        const std::string bytes = file_bytes(path);
        EXPECT_EQ(las_bytes(pts, o), bytes) << where;
        const LasFile m = read_bytes(bytes);
        ASSERT_EQ(m.points.size(), pts.size());
        expect_same(m.points.back(), pts.back(), where + " from memory");
        if (extra && minor == 4) {  // the extra bytes are declared in an Extra Bytes VLR
          const bool declared = std::any_of(r.vlrs.begin(), r.vlrs.end(), [](const LasVlr& v) {
            return v.user_id == "LASF_Spec" && v.record_id == 4 && v.data.size() == 192;
          });
          EXPECT_TRUE(declared) << where;
        }
      }
    }
  }
}

TEST(Las, CoordinatesAreQuantisedByTheScale) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> d(-1000, 1000);
  std::vector<LasPoint> pts(1000);
  for (auto& p : pts) {
    p.x = 500000 + d(rng);
    p.y = 4e6 + d(rng);
    p.z = 200 + d(rng) / 10;
  }
  LasWriteOptions o;
  o.point_format = 0;
  o.version_minor = 2;
  o.scale = {0.01, 0.01, 0.001};
  const LasFile r = read_bytes(las_bytes(pts, o));
  // The automatic offset is the floored minimum.
  EXPECT_EQ(r.header.offset.x(), std::floor(std::min_element(pts.begin(), pts.end(), [](auto& a, auto& b) {
                                                return a.x < b.x;
                                              })->x));
  for (size_t i = 0; i < pts.size(); ++i) {
    EXPECT_LE(std::abs(r.points[i].x - pts[i].x), 0.005 + 1e-9);
    EXPECT_LE(std::abs(r.points[i].y - pts[i].y), 0.005 + 1e-9);
    EXPECT_LE(std::abs(r.points[i].z - pts[i].z), 0.0005 + 1e-9);
  }
  // What was read sits exactly on the grid: a second round trip changes nothing.
  const LasFile again = read_bytes(las_bytes(r.points, o));
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_EQ(again.points[i].x, r.points[i].x);
}

TEST(Las, StreamingChunksEqualTheWholeRead) {
  const LasFile all = read_las(kHaystack);
  LasReader reader(kHaystack);
  std::vector<LasPoint> chunk;
  size_t total = 0, chunks = 0;
  while (size_t n = reader.read(chunk, 1000)) {
    ASSERT_LE(n, 1000u);
    ASSERT_EQ(chunk.size(), n);
    for (size_t i = 0; i < n; i += 97) expect_same(chunk[i], all.points[total + i], "chunk");
    total += n;
    ++chunks;
  }
  EXPECT_EQ(total, 21932u);
  EXPECT_EQ(chunks, 22u);
  EXPECT_EQ(reader.points_read(), 21932u);
  EXPECT_EQ(reader.read(chunk, 10), 0u);
  reader.rewind();
  ASSERT_EQ(reader.read(chunk, 3), 3u);
  expect_same(chunk[2], all.points[2], "after rewind");
}

TEST(Las, RealHaystackRockFileHasItsKnownHeaderAndCrs) {
  const LasFile f = read_las(kHaystack);
  const LasHeader& h = f.header;
  EXPECT_EQ(h.version_major, 1);
  EXPECT_EQ(h.version_minor, 2);
  EXPECT_EQ(h.point_format, 0);
  EXPECT_EQ(h.record_length, 20);
  EXPECT_EQ(h.point_count, 21932u);
  EXPECT_EQ(h.legacy_point_count, 21932u);
  EXPECT_EQ(h.points_by_return[0], 21932u);
  EXPECT_EQ(h.scale, Eigen::Vector3d(0.01, 0.01, 0.001));
  EXPECT_EQ(h.offset, Eigen::Vector3d(2000000, 200000, 0));
  EXPECT_EQ(h.min, Eigen::Vector3d(2230738.84, 252070.78, -1.316));
  EXPECT_EQ(h.max, Eigen::Vector3d(2231104.52, 252410.10, 80.815));
  EXPECT_EQ(h.system_id, "LAStools (c) by rapidlasso GmbH");
  EXPECT_EQ(h.vlr_count, 1u);
  EXPECT_EQ(f.crs.source, "geotiff");
  EXPECT_EQ(f.crs.horizontal, "EPSG:3645");
  EXPECT_EQ(f.crs.horizontal_epsg, 3645);
  EXPECT_EQ(f.crs.vertical_epsg, 5703);
  EXPECT_EQ(f.crs.linear_unit_m, 1.0);
  EXPECT_EQ(f.crs.vertical_unit_m, 1.0);
  EXPECT_FALSE(f.crs.vertical_unit_assumed);
  ASSERT_EQ(f.points.size(), 21932u);
  // The points span exactly the header's bounds.
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(1e300), hi = -lo;
  std::vector<double> xs, ys;
  for (const auto& p : f.points) {
    lo = lo.cwiseMin(Eigen::Vector3d(p.x, p.y, p.z));
    hi = hi.cwiseMax(Eigen::Vector3d(p.x, p.y, p.z));
    xs.push_back(p.x);
    ys.push_back(p.y);
    EXPECT_EQ(p.return_number, 1);
    EXPECT_EQ(p.number_of_returns, 1);
  }
  EXPECT_NEAR((lo - h.min).norm(), 0, 1e-9);
  EXPECT_NEAR((hi - h.max).norm(), 0, 1e-9);
  // The median point in geodetic coordinates: 45.88457 N, 123.96637 W (PROJ's cs2cs).
  const double mx = median(xs), my = median(ys);
  const LasGeodeticConverter conv(f.crs, kHaystack);
  const skyreg::geo::Geodetic g = conv.to_geodetic(mx, my, 10.0);
  EXPECT_NEAR(g.lat_deg, 45.88457, 1e-5);
  EXPECT_NEAR(g.lon_deg, -123.96637, 1e-5);
  EXPECT_EQ(g.alt_m, 10.0);  // metres over NAVD88: no geoid applied
  if (have_cs2cs()) {
    const auto ref = cs2cs("EPSG:3645", {{mx, my}});
    ASSERT_EQ(ref.size(), 1u);
    EXPECT_NEAR(g.lat_deg, ref[0].first, 1e-9);
    EXPECT_NEAR(g.lon_deg, ref[0].second, 1e-9);
  }
  const auto all = conv.to_geodetic(f.points);
  ASSERT_EQ(all.size(), f.points.size());
  EXPECT_NEAR(all[0].lat_deg, conv.to_geodetic(f.points[0].x, f.points[0].y, 0).lat_deg, 1e-12);
  EXPECT_EQ(all[0].alt_m, f.points[0].z);
}

TEST(Las, StatePlaneFeetMatchCs2csToAMillimetre) {
  // NY Long Island in US survey feet; z in feet too (no vertical unit stated: the linear unit).
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> e(950000, 1050000), n(150000, 260000), z(-20, 400);
  std::vector<LasPoint> pts(200);
  for (auto& p : pts) {
    p.x = e(rng);
    p.y = n(rng);
    p.z = z(rng);
  }
  const double ftus = 1200.0 / 3937.0;
  for (int minor : {2, 4}) {
    LasWriteOptions o;
    o.version_minor = minor;
    o.point_format = minor == 4 ? 6 : 1;
    o.scale = Eigen::Vector3d::Constant(0.001);
    o.crs = minor == 4 ? "EPSG:2263+6360" : "EPSG:2263";  // 6360: NAVD88 height (ftUS)
    const std::string path = temp_path("las", "ny_" + std::to_string(minor) + ".las");
    write_las(path, pts, o);
    const LasFile f = read_las(path);
    EXPECT_EQ(f.crs.horizontal, "EPSG:2263");
    EXPECT_NEAR(f.crs.linear_unit_m, ftus, 1e-15);
    EXPECT_NEAR(f.crs.vertical_unit_m, ftus, 1e-15);
    EXPECT_EQ(f.crs.vertical_epsg, minor == 4 ? 6360 : 0);
    EXPECT_EQ(f.crs.vertical_unit_assumed, minor != 4);
    const LasGeodeticConverter conv(f.crs, path);
    const auto g = conv.to_geodetic(f.points);
    for (size_t i = 0; i < pts.size(); ++i) EXPECT_NEAR(g[i].alt_m, f.points[i].z * ftus, 1e-12);
    if (!have_cs2cs()) GTEST_SKIP() << "cs2cs (proj-bin) not installed";
    std::vector<std::pair<double, double>> xy;
    for (const auto& p : f.points) xy.emplace_back(p.x, p.y);
    const auto ref = cs2cs("EPSG:2263", xy);
    ASSERT_EQ(ref.size(), pts.size());
    constexpr double kPi = 3.14159265358979323846, R = 6371008.8;
    double worst = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      const double dn = (g[i].lat_deg - ref[i].first) * kPi / 180 * R;
      const double de = (g[i].lon_deg - ref[i].second) * kPi / 180 * R * std::cos(ref[i].first * kPi / 180);
      worst = std::max(worst, std::hypot(dn, de));
    }
    EXPECT_LT(worst, 1e-3) << "LAS 1." << minor;
  }
}

TEST(Las, WriterRefusesWhatAFormatCannotHold) {
  LasPoint p;
  p.classification = 40;
  LasWriteOptions o;
  o.version_minor = 2;
  o.point_format = 1;
  EXPECT_TRUE(contains(error_of([&] { (void)las_bytes({p}, o, "out.las"); }), "class 40 needs point format 6-10"));
  o.point_format = 6;
  EXPECT_TRUE(contains(error_of([&] { (void)las_bytes({p}, o, "out.las"); }), "needs LAS 1.4"));
  o.version_minor = 4;
  EXPECT_EQ(read_bytes(las_bytes({p}, o)).points[0].classification, 40);
  p.x = 1e12;  // 1e15 mm does not fit 32 bits
  o.auto_offset = false;
  EXPECT_TRUE(contains(error_of([&] { (void)las_bytes({p}, o, "out.las"); }), "does not fit"));
  o.version_minor = 2;
  o.point_format = 0;
  p.classification = 2;
  o.crs = "+proj=tmerc +lat_0=0 +lon_0=-87 +k=1 +x_0=0 +y_0=0 +ellps=WGS84 +units=m +type=crs";
  p.x = 0;
  EXPECT_TRUE(contains(error_of([&] { (void)las_bytes({p}, o, "out.las"); }), "write LAS 1.4"));
  o.version_minor = 4;  // as WKT it is fine
  const LasFile r = read_bytes(las_bytes({p}, o));
  EXPECT_EQ(r.crs.source, "wkt");
  EXPECT_EQ(r.crs.horizontal_epsg, 0);
  EXPECT_FALSE(r.crs.horizontal.empty());
  EXPECT_EQ(LasGeodeticConverter(r.crs, "x").to_geodetic(0, 0, 0).lon_deg, -87.0);
  // A failed write leaves neither the file nor a temporary behind.
  const std::string out = temp_path("las_fail", "bad.las");
  o.point_format = 12;
  EXPECT_THROW(write_las(out, {p}, o), skyreg::Error);
  EXPECT_TRUE(std::filesystem::is_empty(std::filesystem::path(out).parent_path()));
}

TEST(Las, NoCrsGivesAClearErrorOnConversion) {
  LasWriteOptions o;
  o.version_minor = 2;
  o.point_format = 0;
  const LasFile f = read_bytes(las_bytes({LasPoint{}}, o));
  EXPECT_TRUE(f.crs.horizontal.empty());
  EXPECT_TRUE(contains(error_of([&] { LasGeodeticConverter c(f.crs, "a.las"); }), "a.las: LAS file has no usable CRS"));
  EXPECT_EQ(LasGeodeticConverter(resolve_las_crs(f.crs, "EPSG:4326"), "a.las").to_geodetic(10, 20, 1).lat_deg, 20.0);
}

// --las-crs for a file that states none: the heights' unit comes from the given CRS (a file of US
// survey feet given as state plane + NAVD88 height in feet), not the metre of a missing record; a
// file that states its own CRS keeps it.
TEST(Las, AGivenCrsSetsTheHeightUnitAndLeavesStatedOnesAlone) {
  const double ft_us = 1200.0 / 3937.0;
  LasCrs none;
  const LasCrs given = resolve_las_crs(none, "EPSG:2263+6360");
  EXPECT_EQ(given.horizontal, "EPSG:2263");
  EXPECT_NEAR(given.linear_unit_m, ft_us, 1e-12);
  EXPECT_NEAR(given.vertical_unit_m, ft_us, 1e-12);
  EXPECT_FALSE(given.vertical_unit_assumed);
  EXPECT_NEAR(LasGeodeticConverter(given, "a.las").to_geodetic(1e6, 2e5, 100).alt_m, 100 * ft_us, 1e-9);
  // Horizontal only: the heights are taken in its unit, and say so.
  const LasCrs plane = resolve_las_crs(none, "EPSG:2263");
  EXPECT_NEAR(plane.vertical_unit_m, ft_us, 1e-12);
  EXPECT_TRUE(plane.vertical_unit_assumed);
  EXPECT_NEAR(resolve_las_crs(none, "EPSG:26918+5703").vertical_unit_m, 1.0, 1e-12);
  // A file's own CRS wins over the fallback.
  LasCrs stated;
  stated.horizontal = "EPSG:26918";
  stated.vertical_unit_m = 1;
  EXPECT_EQ(resolve_las_crs(stated, "EPSG:2263").horizontal, "EPSG:26918");
  EXPECT_TRUE(contains(error_of([&] { (void)resolve_las_crs(none, "EPSG:5703"); }), "--las-crs 'EPSG:5703'"));
}

TEST(LasHostile, TruncatedFilesAndBadSignatures) {
  const std::string good = small_las();
  ASSERT_EQ(read_bytes(good).points.size(), 10u);
  EXPECT_TRUE(contains(read_error(""), "not a LAS file"));
  EXPECT_TRUE(contains(read_error(good.substr(0, 100)), "mem.las: truncated LAS header"));
  EXPECT_TRUE(contains(read_error(good.substr(0, good.size() - 5)), "LAS header claims 10 points but the file holds only 9"));
  std::string bad = good;
  bad[3] = 'X';
  EXPECT_TRUE(contains(read_error(bad), "not a LAS file (the signature is not \"LASF\")"));
  bad = good;
  bad[25] = 5;
  EXPECT_TRUE(contains(read_error(bad), "unsupported LAS version 1.5"));
  bad = good;
  bad[24] = 2;
  bad[25] = 0;
  EXPECT_TRUE(contains(read_error(bad), "unsupported LAS version 2.0"));
  bad = good;
  bad[104] = 11;
  EXPECT_TRUE(contains(read_error(bad), "unsupported point data format 11"));
  bad = good;
  put_u16(bad, 105, 27);  // format 1 needs 28
  EXPECT_TRUE(contains(read_error(bad), "point record length 27 is shorter than point data format 1's 28 bytes"));
  bad = good;
  put_u32(bad, 96, 100);  // offset to points inside the header
  EXPECT_TRUE(contains(read_error(bad), "lies inside the 227-byte header"));
  bad = good;
  put_u32(bad, 96, uint32_t(good.size() + 1));
  EXPECT_TRUE(contains(read_error(bad), "lies past the end of the file"));
  bad = good;
  put_u16(bad, 94, 200);
  EXPECT_TRUE(contains(read_error(bad), "header size 200 is smaller than LAS 1.2's 227 bytes"));
  std::string zero_scale = good;
  put_u64(zero_scale, 131, 0);
  EXPECT_TRUE(contains(read_error(zero_scale), "invalid scale factor"));
  // Every truncation of a valid file is a clean error or a clean read, never a crash.
  for (size_t n = 0; n < good.size(); ++n) {
    const std::string e = read_error(good.substr(0, n));
    EXPECT_TRUE(contains(e, "mem.las: ")) << n << ": " << e;
  }
}

// GeoTIFF keys whose EPSG code (UTM, metres) and ProjLinearUnits (US survey feet) disagree: x/y
// would be placed in metres while the heights took feet, so the file's CRS is not used at all.
TEST(Las, ContradictoryGeoKeysAreNotUsed) {
  std::string las = small_las();
  const size_t keys = 227 + 54;  // the GeoKey VLR's payload: 4 header shorts, then 8 bytes a key
  ASSERT_EQ(get_u16_at(las, keys + 8 + 3 * 8), 3076);
  ASSERT_EQ(get_u16_at(las, keys + 8 + 3 * 8 + 6), 9001);
  EXPECT_EQ(read_bytes(las).crs.horizontal, "EPSG:32616");
  put_u16(las, keys + 8 + 3 * 8 + 6, 9003);
  const LasFile f = read_bytes(las);
  EXPECT_TRUE(f.crs.horizontal.empty());
  EXPECT_TRUE(contains(f.crs.note, "contradict")) << f.crs.note;
  EXPECT_EQ(resolve_las_crs(f.crs, "EPSG:32616+5703").horizontal, "EPSG:32616");  // --las-crs is then taken
  // The foot against the US survey foot (2 ppm apart, mixed up by writers) is no contradiction.
  LasWriteOptions o;
  o.version_minor = 2;
  o.point_format = 1;
  o.crs = "EPSG:2263";
  std::string ft = las_bytes({LasPoint{}}, o);
  ASSERT_EQ(get_u16_at(ft, keys + 8 + 3 * 8), 3076);
  ASSERT_EQ(get_u16_at(ft, keys + 8 + 3 * 8 + 6), 9003);  // US survey foot
  put_u16(ft, keys + 8 + 3 * 8 + 6, 9002);                // the foot
  EXPECT_EQ(read_bytes(ft).crs.horizontal, "EPSG:2263") << read_bytes(ft).crs.note;
  // --las-crs-force: the given CRS over the file's own.
  EXPECT_EQ(resolve_las_crs(read_bytes(small_las()).crs, "EPSG:26916", 0, true).horizontal, "EPSG:26916");
}

TEST(LasHostile, VlrsRunningPastTheEnd) {
  const std::string good = small_las();
  // The GeoKey VLR starts right after the 227-byte header; its length field is at +20.
  std::string bad = good;
  put_u16(bad, 227 + 20, 60000);
  EXPECT_TRUE(contains(read_error(bad), "VLR 1 of 1 (LASF_Projection 34735, 60000 bytes) runs past the end of the file"));
  bad = good;
  put_u16(bad, 227 + 20, 200);
  EXPECT_TRUE(contains(read_error(bad), "runs into the point data"));
  bad = good;
  put_u32(bad, 100, 4000000000u);  // VLR count: the second "VLR" would overlap the points
  EXPECT_TRUE(contains(read_error(bad), "VLR 2 of 4000000000 runs into the point data"));
  // A GeoKey directory claiming more keys than its record holds.
  bad = good;
  put_u16(bad, 227 + 54 + 6, 1000);
  EXPECT_TRUE(contains(read_error(bad), "GeoKeyDirectory claims 1000 keys but its record holds only"));
  // LAS 1.4: an EVLR claimed past the end.
  std::string v14 = small_las(4, 6);
  put_u64(v14, 235, v14.size() - 10);  // start of first EVLR
  put_u32(v14, 243, 1);
  EXPECT_TRUE(contains(read_error(v14), "extended VLR 1 of 1 runs past the end of the file"));
  put_u64(v14, 235, v14.size() - 60);
  put_u64(v14, v14.size() - 60 + 20, uint64_t(1) << 60);
  EXPECT_TRUE(contains(read_error(v14), "past the end of the file"));
}

TEST(LasHostile, HugePointCountsAreRefusedBeforeAllocatingUnderAMemoryLimit) {
  std::string legacy = small_las();
  put_u32(legacy, 107, 0xFFFFFFF0u);  // 4 billion points of 28 bytes in a ~600-byte file
  const std::string p12 = temp_path("las", "huge12.las");
  write_bytes(p12, legacy);
  std::string v14 = small_las(4, 6);
  put_u64(v14, 247, uint64_t(1) << 50);  // 1.4's 64-bit count
  const std::string p14 = temp_path("las", "huge14.las");
  write_bytes(p14, v14);
  const std::string e12 = error_under_memory_limit([&] { (void)read_las(p12); });
  EXPECT_TRUE(contains(e12, "Error: " + p12 + ": LAS header claims 4294967280 points but the file holds only 10")) << e12;
  const std::string e14 = error_under_memory_limit([&] {
    LasReader r(p14);
    std::vector<LasPoint> chunk;
    while (r.read(chunk)) {
    }
  });
  EXPECT_TRUE(contains(e14, "LAS header claims 1125899906842624 points but the file holds only 10")) << e14;
  // The limit is real: the same child cannot allocate a gigabyte.
  EXPECT_EQ(error_under_memory_limit([] { std::vector<char> big(size_t(1) << 30, 1); (void)big; }), "bad_alloc");
}

TEST(LasHostile, CompressionIsToldByTheFormatBitsNotByTheName) {
  const std::string good = small_las();
  const std::string laz_name = temp_path("las", "tile.laz");
  write_bytes(laz_name, good);  // LAS bytes named .laz: read as what they are
  EXPECT_EQ(read_las(laz_name).points.size(), read_bytes(good).points.size());
  std::string bad = good;
  bad[104] = char(1 | 0x80);  // LASzip's compressed-format bit, without its record
  EXPECT_TRUE(contains(read_error(bad), "mem.las: is marked compressed (LAZ) but has no LASzip record")) << read_error(bad);
  std::string left = good;  // a LASzip record left in an uncompressed file: the records are read as stored
  for (size_t i = 0; i < 16; ++i) left[227 + 2 + i] = i < 14 ? "laszip encoded"[i] : '\0';
  put_u16(left, 227 + 18, 22204);
  EXPECT_EQ(read_bytes(left).points.size(), read_bytes(good).points.size());
}

TEST(LasHostile, RandomCorruptionNeverCrashes) {
  std::mt19937_64 rng(5);
  for (int minor : {2, 4}) {
    const std::string good = small_las(minor, minor == 4 ? 10 : 3);
    // Fewer trials for 1.4: a damaged WKT can cost PROJ tens of milliseconds to reject.
    for (int trial = 0; trial < (minor == 4 ? 400 : 2000); ++trial) {
      std::string b = good;
      const int flips = 1 + int(rng() % 4);
      for (int k = 0; k < flips; ++k) b[rng() % std::min<size_t>(b.size(), 700)] = char(rng());
      try {
        const LasFile f = read_bytes(b);
        EXPECT_LE(f.points.size(), b.size() / 20);
      } catch (const skyreg::Error& e) {
        EXPECT_TRUE(contains(e.what(), "mem.las: ")) << e.what();
      }
    }
  }
}
