// Earth models: known values from independent tools and round trips on both models.
#include <gtest/gtest.h>

#include <random>

#include "skyreg/core/error.hpp"
#include "skyreg/geo/earth_model.hpp"
#include "skyreg/geo/enu.hpp"

using namespace skyreg::geo;

namespace {
struct EcefCase {
  double lat, lon, h, x, y, z;
};
// WGS84 values printed by PROJ 9.1 `cs2cs -f %.6f EPSG:4979 EPSG:4978` and GeographicLib's
// `CartConvert -p 6` (both agree to the printed micrometre); poles and equator by definition.
const EcefCase kWgs84[] = {
    {41.8536701, -87.6616503, 285.11, 194132.037254, -4754109.368419, 4233701.762844},
    {0, 0, 0, 6378137.0, 0, 0},
    {90, 0, 0, 0, 0, 6356752.314245},
    {-33.8688, 151.2093, 58, -4646093.477288, 2553229.535817, -3534404.710910},
    {27.9881, 86.9250, 8848.86, 302769.934269, 5636026.225470, 2979493.490937},
    {-89.5, -45, -2000, 39476.932646, -39476.932646, -6354508.713577},
};
// The SkyReg sphere, from `CartConvert -e 6371008.8 0 -p 6`.
const EcefCase kSphere[] = {
    {41.8536701, -87.6616503, 285.11, 193625.918469, -4741714.999658, 4251121.493597},
    {-33.8688, 151.2093, 58, -4636074.114810, 2547723.462310, -3550551.243349},
};
}  // namespace

TEST(EarthModel, Wgs84MatchesProjAndGeographicLibTools) {
  const EarthModel e = EarthModel::wgs84();
  for (const auto& c : kWgs84) {
    const Eigen::Vector3d x = e.to_ecef({c.lat, c.lon, c.h});
    EXPECT_NEAR(x.x(), c.x, 2e-6);
    EXPECT_NEAR(x.y(), c.y, 2e-6);
    EXPECT_NEAR(x.z(), c.z, 2e-6);
  }
}

TEST(EarthModel, SphereMatchesCartConvertAndClosedForm) {
  const EarthModel s = EarthModel::sphere();
  EXPECT_TRUE(s.is_sphere());
  EXPECT_EQ(s.equatorial_radius_m(), 6371008.8);
  for (const auto& c : kSphere) {
    const Eigen::Vector3d x = s.to_ecef({c.lat, c.lon, c.h});
    EXPECT_NEAR(x.x(), c.x, 2e-6);
    EXPECT_NEAR(x.y(), c.y, 2e-6);
    EXPECT_NEAR(x.z(), c.z, 2e-6);
    // On a sphere geodetic latitude is geocentric latitude and altitude is |X| - R.
    EXPECT_NEAR(x.norm() - 6371008.8, c.h, 1e-6);
  }
}

TEST(EarthModel, Wgs84ReverseMatchesCartConvert) {
  // `echo 1000000 -4500000 4400000 | CartConvert -r -p 9`
  const Geodetic g = EarthModel::wgs84().to_geodetic({1000000, -4500000, 4400000});
  EXPECT_NEAR(g.lat_deg, 43.85834141956406, 1e-11);
  EXPECT_NEAR(g.lon_deg, -77.47119229084849, 1e-11);
  EXPECT_NEAR(g.alt_m, 4682.155975967, 1e-6);
}

TEST(EarthModel, RoundTripBelowAMicrometreOnBothModels) {
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> lat(-90, 90), lon(-180, 180), h(-500, 20000);
  for (const EarthModel& e : {EarthModel::wgs84(), EarthModel::sphere()}) {
    double worst = 0;
    for (int i = 0; i < 20000; ++i) {
      const Geodetic g{lat(rng), lon(rng), h(rng)};
      const Eigen::Vector3d x = e.to_ecef(g);
      const Eigen::Vector3d back = e.to_ecef(e.to_geodetic(x));
      worst = std::max(worst, (back - x).norm());
    }
    EXPECT_LT(worst, 1e-6) << e.name();
  }
}

TEST(EarthModel, VectorisedFormsEqualScalarAndPropagateNaN) {
  const EarthModel e = EarthModel::wgs84();
  std::vector<double> lat{10, 20, NAN, -45}, lon{5, -170, 3, 179.9}, alt{0, 100, 0, -30};
  std::vector<double> xyz(12), la(4), lo(4), al(4);
  e.to_ecef(4, lat.data(), lon.data(), alt.data(), xyz.data(), 2);
  e.to_geodetic(4, xyz.data(), la.data(), lo.data(), al.data(), 2);
  for (int i : {0, 1, 3}) {
    const Eigen::Vector3d x = e.to_ecef({lat[i], lon[i], alt[i]});
    EXPECT_EQ(x.x(), xyz[3 * i]);
    EXPECT_NEAR(la[i], lat[i], 1e-12);
    EXPECT_NEAR(lo[i], lon[i], 1e-12);
    EXPECT_NEAR(al[i], alt[i], 1e-7);
  }
  EXPECT_TRUE(std::isnan(xyz[6]) && std::isnan(la[2]));
}

TEST(EarthModel, ParseNamesAndRefuseUnknown) {
  EXPECT_TRUE(EarthModel::parse("sphere").is_sphere());
  EXPECT_FALSE(EarthModel::parse("wgs84").is_sphere());
  EXPECT_EQ(EarthModel::parse("sphere:6371000").equatorial_radius_m(), 6371000.0);
  EXPECT_EQ(EarthModel::parse(EarthModel::parse("sphere:6371000").name()).equatorial_radius_m(), 6371000.0);
  EXPECT_THROW(EarthModel::parse("grs80"), skyreg::Error);
  EXPECT_THROW(EarthModel::parse("sphere:-3"), skyreg::Error);
  EXPECT_THROW(EarthModel::parse("sphere:abc"), skyreg::Error);
}

TEST(EnuFrame, AxesPointEastNorthUp) {
  for (const EarthModel& e : {EarthModel::wgs84(), EarthModel::sphere()}) {
    const Geodetic o{41.85, -87.66, 180};
    const EnuFrame f(o, e);
    EXPECT_NEAR(f.ecef_to_enu(e.to_ecef(o)).norm(), 0, 1e-9);
    const Eigen::Vector3d up = f.geodetic_to_enu({o.lat_deg, o.lon_deg, o.alt_m + 50});
    EXPECT_NEAR(up.z(), 50, 1e-6);
    EXPECT_NEAR(up.head<2>().norm(), 0, 1e-6);
    const Eigen::Vector3d north = f.geodetic_to_enu({o.lat_deg + 1e-4, o.lon_deg, o.alt_m});
    EXPECT_GT(north.y(), 11.0);
    EXPECT_NEAR(north.x(), 0, 1e-6);
    const Eigen::Vector3d east = f.geodetic_to_enu({o.lat_deg, o.lon_deg + 1e-4, o.alt_m});
    EXPECT_GT(east.x(), 8.0);
    EXPECT_NEAR(east.y(), 0, 1e-3);
    const Geodetic back = f.enu_to_geodetic({123, -45, 6});
    EXPECT_NEAR((f.geodetic_to_enu(back) - Eigen::Vector3d(123, -45, 6)).norm(), 0, 1e-6);
    const Eigen::Matrix3d R = f.enu_to_ecef_rotation();
    EXPECT_NEAR((R.transpose() * R - Eigen::Matrix3d::Identity()).norm(), 0, 1e-12);
  }
}
