// Haversine (the benchmark's definition) and Karney geodesics against published and tool values.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "skyreg/geo/distance.hpp"

using namespace skyreg::geo;

TEST(Geodesic, JfkToHeathrowMatchesGeographicLibDocumentation) {
  // The worked example of GeographicLib's GeodSolve documentation: `echo 40.6 -73.8 51.6 -0.5 | GeodSolve -i`
  // gives azi1 51.198882845579, azi2 107.821776735514, s12 5551759.400319 m.
  const GeodesicResult r = geodesic_inverse(40.6, -73.8, 51.6, -0.5, EarthModel::wgs84());
  EXPECT_NEAR(r.distance_m, 5551759.400319, 1e-6);
  EXPECT_NEAR(r.azimuth1_deg, 51.198882845579, 1e-10);
  EXPECT_NEAR(r.azimuth2_deg, 107.821776735514, 1e-10);
}

TEST(Geodesic, MoreToolValuesIncludingNearAntipodal) {
  // `GeodSolve -i -p 9` on WGS84, and `-e 6371008.8 0` for the sphere.
  const EarthModel w = EarthModel::wgs84();
  EXPECT_NEAR(geodesic_distance_m(-33.8688, 151.2093, 41.8781, -87.6298, w), 14871237.127478464, 1e-6);
  EXPECT_NEAR(geodesic_distance_m(0, 0, 0.5, 179.5, w), 19936288.578965314, 1e-6);
  EXPECT_NEAR(geodesic_distance_m(41.85, -87.66, 41.851, -87.659, w), 138.683102327, 1e-8);
  EXPECT_NEAR(geodesic_distance_m(40.6, -73.8, 51.6, -0.5, EarthModel::sphere()), 5536891.987227633, 1e-6);
}

TEST(Haversine, KnownValues) {
  EXPECT_EQ(haversine_m(41.85, -87.66, 41.85, -87.66), 0.0);
  // Quarter of a great circle and a full half.
  EXPECT_NEAR(haversine_m(0, 0, 0, 90), M_PI / 2 * 6371008.8, 1e-6);
  EXPECT_NEAR(haversine_m(90, 0, -90, 0), M_PI * 6371008.8, 1e-6);
  // One arc-degree of latitude on the given radius.
  EXPECT_NEAR(haversine_m(10, 20, 11, 20, 1000.0), M_PI / 180 * 1000.0, 1e-9);
  // Across the antimeridian the short way round.
  EXPECT_NEAR(haversine_m(0, 179.9999, 0, -179.9999), 0.0002 * M_PI / 180 * 6371008.8, 1e-6);
  // Antipodes: the clamp keeps asin's argument at 1.
  EXPECT_NEAR(haversine_m(0, 0, 0, 180), M_PI * 6371008.8, 1e-6);
}

TEST(Haversine, EqualsGeodesicOnTheSameSphere) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> lat(-89, 89), lon(-180, 180), d(-0.01, 0.01);
  const EarthModel s = EarthModel::sphere();
  for (int i = 0; i < 2000; ++i) {
    const double a = lat(rng), b = lon(rng), c = a + d(rng), e = b + d(rng);
    const double h = haversine_m(a, b, c, e), g = geodesic_distance_m(a, b, c, e, s);
    EXPECT_NEAR(h, g, 1e-6 + 1e-9 * g);
  }
}

TEST(Haversine, VectorisedEqualsScalar) {
  std::vector<double> a{1, 2, 3}, b{4, 5, 6}, c{1.001, 2.002, 3.003}, e{4, 5.01, 6.02}, out(3);
  haversine_m(3, a.data(), b.data(), c.data(), e.data(), out.data());
  for (int i = 0; i < 3; ++i) EXPECT_EQ(out[i], haversine_m(a[i], b[i], c[i], e[i]));
}

TEST(WrapLon, MatchesPythonModulo) {
  EXPECT_DOUBLE_EQ(wrap_lon_diff_deg(359.0), -1.0);
  EXPECT_DOUBLE_EQ(wrap_lon_diff_deg(-359.0), 1.0);
  EXPECT_DOUBLE_EQ(wrap_lon_diff_deg(180.0), -180.0);
  EXPECT_DOUBLE_EQ(wrap_lon_diff_deg(-180.0), -180.0);
  EXPECT_DOUBLE_EQ(wrap_lon_diff_deg(10.5), 10.5);
}

TEST(Haversine, BatchedKernelEqualsTheFormula) {
  // Small offsets (series path), large ones and antimeridian crossings (exact path), equal points.
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> lat(-89.9, 89.9), lon(-180, 180), u(0, 1);
  const size_t n = 20000;
  std::vector<double> a(n), b(n), c(n), d(n), out(n);
  for (size_t i = 0; i < n; ++i) {
    a[i] = lat(rng);
    b[i] = lon(rng);
    const double scale = std::pow(10.0, -8 + 9 * u(rng));  // 1e-8 .. 10 degrees
    c[i] = std::clamp(a[i] + scale * (u(rng) - 0.5), -90.0, 90.0);
    d[i] = b[i] + scale * (u(rng) - 0.5);
    if (i % 97 == 0) { c[i] = a[i]; d[i] = b[i]; }
    if (i % 101 == 0) d[i] = b[i] > 0 ? b[i] - 359.99 : b[i] + 359.99;
  }
  // Chunks with a reference latitude near and far from the data.
  for (size_t s = 0; s < n; s += 1000) haversine_many_m(1000, &a[s], &b[s], &c[s], &d[s], &out[s], a[s]);
  double worst_rel = 0;
  for (size_t i = 0; i < n; ++i) {
    const double ref = haversine_m(a[i], b[i], c[i], d[i]);
    if (ref == 0) EXPECT_EQ(out[i], 0.0);
    else worst_rel = std::max(worst_rel, std::abs(out[i] - ref) / ref);
    EXPECT_NEAR(out[i], ref, 1e-9);
  }
  EXPECT_LT(worst_rel, 1e-12);
}

TEST(Haversine, BatchedKernelNearThePoles) {
  // Near a pole cos(lat) cancels in the kernel's angle-sum form; it must fall back to the formula.
  std::vector<double> a, b, c, d;
  for (double lat : {89.5, 89.99, 89.9999, 89.99999, 90.0, -89.99999})
    for (double dlon : {1e-6, 0.01, 0.5}) {
      a.push_back(lat);
      b.push_back(10);
      c.push_back(lat > 0 ? lat - 1e-7 : lat + 1e-7);
      d.push_back(10 + dlon);
    }
  std::vector<double> out(a.size());
  haversine_many_m(a.size(), a.data(), b.data(), c.data(), d.data(), out.data(), 89.5);
  for (size_t i = 0; i < a.size(); ++i) {
    const double ref = haversine_m(a[i], b[i], c[i], d[i]);
    EXPECT_NEAR(out[i], ref, 1e-12 * ref + 1e-12) << a[i] << " " << d[i];
  }
}
