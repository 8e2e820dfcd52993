// CRS transforms through PROJ, checked against PROJ's own cs2cs command-line tool output.
#include <gtest/gtest.h>

#include "skyreg/core/error.hpp"
#include "skyreg/geo/crs.hpp"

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
