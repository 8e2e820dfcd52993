// Embree scenes: known intersections, normals facing the ray, occlusion, bad meshes.
#include <gtest/gtest.h>

#include <cmath>

#include "skyreg/core/error.hpp"
#include "skyreg/raycast/scene.hpp"

using namespace skyreg::raycast;

namespace {
TriangleMesh unit_quad_at(float z, uint16_t material) {  // [0,10]^2 at height z
  TriangleMesh m;
  const uint32_t a = m.add_vertex({0, 0, z}), b = m.add_vertex({10, 0, z}), c = m.add_vertex({10, 10, z}),
                 d = m.add_vertex({0, 10, z});
  m.add_quad(a, b, c, d, material);
  return m;
}
}  // namespace

TEST(Scene, HitsTheNearestSurfaceExactlyOnTheRay) {
  TriangleMesh m = unit_quad_at(0, 3);
  m.append(unit_quad_at(5, 7));
  const Scene s(m);
  EXPECT_EQ(s.triangle_count(), 4u);
  const Eigen::Vector3d o(2.5, 3.5, 20), d = Eigen::Vector3d(0.1, 0.2, -1).normalized();
  const Hit h = s.intersect(o, d);
  ASSERT_TRUE(h.hit);
  EXPECT_EQ(h.material, 7);  // the upper quad
  EXPECT_NEAR(h.point.z(), 5.0, 1e-4);
  EXPECT_NEAR((h.point - (o + h.t * d)).norm(), 0, 1e-12);  // on the ray by construction
  EXPECT_GT(h.normal.z(), 0.99f);                           // facing the ray (up)
  const Hit below = s.intersect({2, 2, 2}, {0, 0, 1});       // between the quads, looking up
  ASSERT_TRUE(below.hit);
  EXPECT_LT(below.normal.z(), -0.99f);
  EXPECT_FALSE(s.intersect({20, 20, 20}, {0, 0, -1}).hit);   // misses
  EXPECT_TRUE(s.occluded({2, 2, 2}, {0, 0, 1}));
  EXPECT_FALSE(s.occluded({2, 2, 2}, {0, 0, 1}, 2.0));       // t_max stops before the quad
  EXPECT_FALSE(s.intersect(o, d, 10.0).hit);
}

TEST(Scene, SharedEdgesAreWatertight) {
  const Scene s(unit_quad_at(0, 1));
  // Rays exactly through the quad's diagonal (the edge both triangles share) must hit.
  for (int i = 1; i < 100; ++i) {
    const double t = i / 10.0;
    EXPECT_TRUE(s.intersect({t, t, 5}, {0, 0, -1}).hit) << t;
  }
}

TEST(Scene, EmptyOrBrokenMeshesAreRefused) {
  EXPECT_THROW(Scene(TriangleMesh{}), skyreg::Error);
  TriangleMesh m = unit_quad_at(0, 1);
  m.triangles.emplace_back(0, 1, 99);
  m.materials.push_back(1);
  EXPECT_THROW(Scene{m}, skyreg::Error);
}

// Packets (neighbouring pixels' rays together) must hit what each ray hits alone: a bumpy
// 40 x 40 heightfield seen obliquely from a camera, packets of every size from 1 to 8.
TEST(Scene, APacketOfRaysHitsWhatEachRayHitsAlone) {
  TriangleMesh m;
  const int n = 40;
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x)
      m.add_vertex({float(x), float(y), float(2 * std::sin(0.7 * x) * std::cos(0.4 * y) + ((x * 7 + y * 3) % 5 == 0 ? 3 : 0))});
  for (int y = 0; y + 1 < n; ++y)
    for (int x = 0; x + 1 < n; ++x)
      m.add_quad(uint32_t(y * n + x), uint32_t(y * n + x + 1), uint32_t((y + 1) * n + x + 1), uint32_t((y + 1) * n + x), 0);
  const Scene s(m);
  const Eigen::Vector3d origin(-10, 15, 25);
  int rays = 0, hits = 0;
  for (int count = 1; count <= Scene::kPacket; ++count)
    for (int row = 0; row < 60; ++row) {
      Eigen::Vector3d d[Scene::kPacket];
      for (int i = 0; i < count; ++i)
        d[i] = Eigen::Vector3d(1.0, -1.0 + 2.0 * (row * count + i) / (60.0 * count), -0.7 + 0.01 * i).normalized();
      Hit packet[Scene::kPacket];
      s.intersect_packet(origin, d, count, packet);
      for (int i = 0; i < count; ++i, ++rays) {
        const Hit one = s.intersect(origin, d[i]);
        ASSERT_EQ(packet[i].hit, one.hit) << count << " " << row << " " << i;
        if (!one.hit) continue;
        ++hits;
        EXPECT_NEAR(packet[i].t, one.t, 1e-4 * one.t);
        EXPECT_NEAR((packet[i].point - one.point).norm(), 0, 1e-3);
        EXPECT_EQ(packet[i].triangle, one.triangle);
        EXPECT_NEAR(packet[i].normal.dot(one.normal), 1.0f, 1e-6f);
      }
    }
  EXPECT_GT(hits, rays / 2);  // the rays look at the surface
  EXPECT_LT(hits, rays);      // and some pass it
  Hit h[Scene::kPacket];
  Eigen::Vector3d d[Scene::kPacket];
  EXPECT_THROW(s.intersect_packet(origin, d, Scene::kPacket + 1, h), skyreg::Error);
}
