#pragma once
// Triangle meshes and ray casting with Embree. Coordinates are a local metric frame (the synthetic
// worlds use ENU metres around the scene origin), small enough for Embree's float precision; hit
// points are recomputed in double as origin + t * direction, so they lie exactly on their rays.
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include <Eigen/Core>

namespace skyreg::raycast {

struct TriangleMesh {
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector3i> triangles;
  std::vector<uint16_t> materials;  // one per triangle

  uint32_t add_vertex(const Eigen::Vector3f& v);
  void add_triangle(uint32_t a, uint32_t b, uint32_t c, uint16_t material);
  void add_quad(uint32_t a, uint32_t b, uint32_t c, uint32_t d, uint16_t material);  // a-b-c-d in order
  void append(const TriangleMesh& other);
  size_t triangle_count() const { return triangles.size(); }
};

struct Hit {
  bool hit = false;
  double t = 0;                 // distance along the (unit) ray direction
  Eigen::Vector3d point = Eigen::Vector3d::Zero();
  Eigen::Vector3f normal = Eigen::Vector3f::UnitZ();  // geometric normal, unit, facing the ray
  uint32_t triangle = 0;
  uint16_t material = 0;
};

class Scene {
 public:
  // How the BVH is built: `quality` (Embree's default, for scenes that take millions of rays) or
  // `fast` (its Morton builder: a 1 Mpx reference surface, 2 M triangles, in 0.2 s instead of 0.6 s,
  // its rays 5-7% slower: 300 renderings of 512x384 in 7.4 s instead of 7.0 s, the two interleaved).
  enum class Build { quality, fast };
  // Builds the BVH; throws skyreg::Error on an empty mesh.
  explicit Scene(const TriangleMesh& mesh, Build build = Build::quality);
  ~Scene();
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  // `direction` must be unit length. Thread-safe.
  Hit intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                double t_max = std::numeric_limits<double>::infinity()) const;
  // Up to 8 rays from one origin at once (Embree's 8-wide packets: neighbouring pixels' rays share
  // most of their BVH traversal): hits[i] is intersect(origin, directions[i]). Thread-safe.
  static constexpr int kPacket = 8;
  void intersect_packet(const Eigen::Vector3d& origin, const Eigen::Vector3d* directions, int count, Hit* hits) const;
  bool occluded(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction,
                double t_max = std::numeric_limits<double>::infinity()) const;
  size_t triangle_count() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  // The Hit of Embree's answer for one ray (geom_id invalid: a miss).
  Hit hit_of(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, unsigned geom_id, float t,
             unsigned triangle) const;
};

}  // namespace skyreg::raycast
