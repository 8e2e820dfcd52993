// CRS transforms through PROJ, checked against PROJ's own cs2cs command-line tool output.
#include <gtest/gtest.h>

#include "skyreg/core/error.hpp"
#include "skyreg/geo/crs.hpp"

#include <atomic>
#include <cmath>
#include <thread>
#include <vector>

using namespace skyreg::geo;

namespace {
struct Case {
  const char* crs;
  double x, y, lat, lon;
};
// `echo X Y 0 | cs2cs -f %.9f CRS EPSG:4326` (PROJ 9.1.1).
const Case kCases[] = {
    {"EPSG:3645", 2230921.68, 252240.44, 45.884572128, -123.967581435},   // Oregon North (m), the LiDAR fixture's CRS
    {"EPSG:3645", 2230738.84, 252070.78, 45.882976466, -123.969840934},
    {"EPSG:2263", 983000, 205000, 40.729354201, -74.004510051},           // NY Long Island, US survey feet
    {"EPSG:2263", 1000000, 250000, 40.852853102, -73.943067844},
    {"EPSG:32616", 447000, 4633000, 41.847125751, -87.638433130},         // UTM 16N (Chicago)
    {"EPSG:3857", -9758000, 5139000, 41.853100850, -87.657605424},        // web mercator
};
}  // namespace

TEST(CrsTransform, AgreesWithCs2cs) {
  for (const auto& c : kCases) {
    const CrsTransform t(c.crs);
    const Geodetic g = t.to_geodetic(c.x, c.y);
    EXPECT_NEAR(g.lat_deg, c.lat, 2e-9) << c.crs;  // 2e-9 deg ~ 0.2 mm
    EXPECT_NEAR(g.lon_deg, c.lon, 2e-9) << c.crs;
  }
}

TEST(CrsTransform, InverseAndArrayForms) {
  // `echo 41.8536701 -87.6616503 0 | cs2cs -f %.6f EPSG:4326 EPSG:32616` -> 445078.198475 4633741.187123
  const CrsTransform t("EPSG:32616");
  const Eigen::Vector3d p = t.inverse({-87.6616503, 41.8536701, 0});
  EXPECT_NEAR(p.x(), 445078.198475, 1e-5);
  EXPECT_NEAR(p.y(), 4633741.187123, 1e-5);
  std::vector<double> x{447000, 445078.198475}, y{4633000, 4633741.187123};
  t.forward(2, x.data(), y.data(), nullptr);
  EXPECT_NEAR(y[0], 41.847125751, 2e-9);
  EXPECT_NEAR(x[1], -87.6616503, 1e-9);
}

TEST(CrsTransform, WktInputAndLinearUnits) {
  const CrsTransform feet("EPSG:2263");
  EXPECT_NEAR(feet.source_linear_unit_m(), 1200.0 / 3937.0, 1e-12);  // US survey foot
  EXPECT_NEAR(CrsTransform("EPSG:3645").source_linear_unit_m(), 1.0, 0);
  EXPECT_EQ(CrsTransform("EPSG:4326").source_linear_unit_m(), 0.0);
  EXPECT_NE(feet.source_name().find("Long Island"), std::string::npos);
}

TEST(CrsTransform, UnknownCrsIsAClearError) {
  try {
    CrsTransform t("EPSG:999999");
    FAIL() << "expected an error";
  } catch (const skyreg::Error& e) {
    EXPECT_NE(std::string(e.what()).find("EPSG:999999"), std::string::npos);
  }
  EXPECT_THROW(CrsTransform("not a crs at all"), skyreg::Error);
}

// A transverse Mercator on the international ellipsoid with a TOWGS84 shift, as GDAL reads many
// national grids: PROJ makes it a BoundCRS. Its axes are metres (it was once taken for degrees).
const char* kBoundTm =
    "+proj=tmerc +lat_0=0 +lon_0=-87 +k=0.9996 +x_0=500000 +y_0=0 +ellps=intl +towgs84=-87,-98,-121,0,0,0,0 "
    "+units=m +no_defs +type=crs";

TEST(CrsDescription, BoundAndCompoundCrssAnswerForTheirHorizontalPart) {
  const CrsDescription b = describe_crs(kBoundTm);
  EXPECT_TRUE(b.bound);
  EXPECT_FALSE(b.geographic);
  EXPECT_DOUBLE_EQ(b.linear_unit_m, 1.0);
  EXPECT_FALSE(b.wgs84_geographic);
  EXPECT_EQ(b.vertical_unit_m, 0.0);
  EXPECT_DOUBLE_EQ(CrsTransform(kBoundTm).source_linear_unit_m(), 1.0);
  // The datum shift is applied: `echo 500000 4633000 0 | cs2cs -f %.9f <kBoundTm> EPSG:4326`.
  const Geodetic g = CrsTransform(describe_crs(kBoundTm).horizontal_wkt).to_geodetic(500000, 4633000);
  const Geodetic direct = CrsTransform(kBoundTm).to_geodetic(500000, 4633000);
  EXPECT_NEAR(g.lat_deg, direct.lat_deg, 1e-12);
  EXPECT_NEAR(g.lon_deg, direct.lon_deg, 1e-12);
  const Geodetic no_shift = CrsTransform("+proj=tmerc +lat_0=0 +lon_0=-87 +k=0.9996 +x_0=500000 +y_0=0 +ellps=intl "
                                         "+units=m +no_defs +type=crs").to_geodetic(500000, 4633000);
  EXPECT_GT(std::abs(g.lat_deg - no_shift.lat_deg) + std::abs(g.lon_deg - no_shift.lon_deg), 1e-4);  // ~100 m
  // NAD83 / New York Long Island (ftUS) + NAVD88 height (ftUS).
  const CrsDescription c = describe_crs("EPSG:2263+6360");
  EXPECT_FALSE(c.geographic);
  EXPECT_NEAR(c.linear_unit_m, 1200.0 / 3937.0, 1e-12);
  EXPECT_NEAR(c.vertical_unit_m, 1200.0 / 3937.0, 1e-12);
  EXPECT_NE(c.vertical_name.find("NAVD88"), std::string::npos) << c.vertical_name;
  EXPECT_NEAR(CrsTransform("EPSG:2263+6360").source_linear_unit_m(), 1200.0 / 3937.0, 1e-12);
  // Its horizontal part transforms like EPSG:2263 itself.
  const Geodetic h = CrsTransform(c.horizontal_wkt).to_geodetic(983000, 205000);
  EXPECT_NEAR(h.lat_deg, 40.729354201, 2e-9);
  EXPECT_NEAR(h.lon_deg, -74.004510051, 2e-9);
  // WGS 84 itself, in either axis order, needs no PROJ for lon/lat; other geographic CRSs do.
  EXPECT_TRUE(describe_crs("EPSG:4326").wgs84_geographic);
  EXPECT_TRUE(describe_crs("OGC:CRS84").wgs84_geographic);
  EXPECT_TRUE(describe_crs("EPSG:4326").geographic);
  EXPECT_FALSE(describe_crs("EPSG:4269").wgs84_geographic);  // NAD83
  EXPECT_FALSE(describe_crs("EPSG:32616").wgs84_geographic);
  const CrsDescription g3 = describe_crs("EPSG:4979");  // WGS 84 3D: heights in metres
  EXPECT_TRUE(g3.geographic);
  EXPECT_DOUBLE_EQ(g3.vertical_unit_m, 1.0);
}

TEST(CrsDescription, CrssThatCannotBePlacedOnTheEarthAreRefusedByName) {
  const char* local = R"(LOCAL_CS["site grid",UNIT["metre",1],AXIS["X",EAST],AXIS["Y",NORTH]])";
  for (const char* crs : {local, "EPSG:4978", "EPSG:5703"}) {
    try {
      describe_crs(crs);
      FAIL() << "expected an error for " << crs;
    } catch (const skyreg::Error& e) {
      EXPECT_NE(std::string(e.what()).find("geographic or projected"), std::string::npos) << e.what();
    }
  }
  EXPECT_THROW(describe_crs("EPSG:999999"), skyreg::Error);
}

TEST(CrsDescription, LengthUnitNamesAsGdalWritesThem) {
  EXPECT_EQ(length_unit_m("m"), 1.0);
  EXPECT_EQ(length_unit_m("metre"), 1.0);
  EXPECT_EQ(length_unit_m("Meters"), 1.0);
  EXPECT_EQ(length_unit_m("ft"), 0.3048);
  EXPECT_EQ(length_unit_m("foot"), 0.3048);
  EXPECT_DOUBLE_EQ(length_unit_m("US survey foot"), 1200.0 / 3937.0);
  EXPECT_DOUBLE_EQ(length_unit_m("ftUS"), 1200.0 / 3937.0);
  EXPECT_DOUBLE_EQ(length_unit_m("us-ft"), 1200.0 / 3937.0);
  EXPECT_DOUBLE_EQ(length_unit_m("Foot_US"), 1200.0 / 3937.0);          // ESRI's name
  EXPECT_DOUBLE_EQ(length_unit_m("foot (US survey)"), 1200.0 / 3937.0);  // GDAL's
  EXPECT_EQ(length_unit_m(""), 0.0);
  EXPECT_EQ(length_unit_m("dn"), 0.0);
}

TEST(SharedCrsTransform, ManyThreadsGetWhatOneDoes) {
  const SharedCrsTransform shared("EPSG:32616");
  const CrsTransform one("EPSG:32616");
  std::vector<std::thread> threads;
  std::atomic<int> wrong{0};
  for (int k = 0; k < 4; ++k)
    threads.emplace_back([&, k] {
      for (int i = 0; i < 2000; ++i) {
        const Eigen::Vector3d p(440000 + 3.0 * i, 4630000 + 7.0 * k, 0);
        if ((shared.forward(p) - one.forward(p)).norm() > 0) ++wrong;
        const Eigen::Vector3d ll = one.forward(p);
        if ((shared.inverse(ll) - p).norm() > 1e-6) ++wrong;
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(wrong.load(), 0);
  std::vector<double> x{447000, 1e30}, y{4633000, 1e30};
  shared.forward(2, x.data(), y.data(), nullptr);
  EXPECT_NEAR(y[0], 41.847125751, 2e-9);
  EXPECT_TRUE(std::isnan(x[1]));  // a point PROJ cannot take
}
