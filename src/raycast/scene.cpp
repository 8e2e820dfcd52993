#include "skyreg/raycast/scene.hpp"

#include <embree3/rtcore.h>

#include <Eigen/Geometry>

#include <string>

#include "skyreg/core/error.hpp"

namespace skyreg::raycast {

uint32_t TriangleMesh::add_vertex(const Eigen::Vector3f& v) {
  vertices.push_back(v);
  return uint32_t(vertices.size() - 1);
}

void TriangleMesh::add_triangle(uint32_t a, uint32_t b, uint32_t c, uint16_t material) {
  triangles.emplace_back(int(a), int(b), int(c));
  materials.push_back(material);
}

void TriangleMesh::add_quad(uint32_t a, uint32_t b, uint32_t c, uint32_t d, uint16_t material) {
  add_triangle(a, b, c, material);
  add_triangle(a, c, d, material);
}

void TriangleMesh::append(const TriangleMesh& o) {
  const int base = int(vertices.size());
  vertices.insert(vertices.end(), o.vertices.begin(), o.vertices.end());
  for (const auto& t : o.triangles) triangles.emplace_back(t.x() + base, t.y() + base, t.z() + base);
  materials.insert(materials.end(), o.materials.begin(), o.materials.end());
}

struct Scene::Impl {
  RTCDevice device = nullptr;
  RTCScene scene = nullptr;
  std::vector<uint16_t> materials;
  std::vector<Eigen::Vector3f> normals;  // per triangle, unit
  ~Impl() {
    if (scene) rtcReleaseScene(scene);
    if (device) rtcReleaseDevice(device);
  }
};

Scene::Scene(const TriangleMesh& mesh, Build build) : impl_(std::make_unique<Impl>()) {
  if (mesh.triangles.empty()) fail("cannot build a ray-casting scene from an empty mesh");
  impl_->device = rtcNewDevice(nullptr);
  if (!impl_->device) fail("Embree could not create a device");
  impl_->scene = rtcNewScene(impl_->device);
  rtcSetSceneFlags(impl_->scene, RTC_SCENE_FLAG_ROBUST);  // watertight: no rays slip through shared edges
  RTCGeometry geom = rtcNewGeometry(impl_->device, RTC_GEOMETRY_TYPE_TRIANGLE);
  auto* v = static_cast<float*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                                        3 * sizeof(float), mesh.vertices.size()));
  auto* idx = static_cast<unsigned*>(rtcSetNewGeometryBuffer(geom, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                                             3 * sizeof(unsigned), mesh.triangles.size()));
  if (!v || !idx) fail("Embree could not allocate the mesh buffers");
  for (size_t i = 0; i < mesh.vertices.size(); ++i)
    for (int k = 0; k < 3; ++k) v[3 * i + k] = mesh.vertices[i][k];
  impl_->normals.resize(mesh.triangles.size());
  for (size_t i = 0; i < mesh.triangles.size(); ++i) {
    const auto& t = mesh.triangles[i];
    for (int k = 0; k < 3; ++k) {
      if (t[k] < 0 || size_t(t[k]) >= mesh.vertices.size()) fail("mesh triangle refers to a missing vertex");
      idx[3 * i + k] = unsigned(t[k]);
    }
    const Eigen::Vector3f n =
        (mesh.vertices[t[1]] - mesh.vertices[t[0]]).cross(mesh.vertices[t[2]] - mesh.vertices[t[0]]);
    impl_->normals[i] = n.norm() > 0 ? n.normalized() : Eigen::Vector3f::UnitZ();
  }
  impl_->materials = mesh.materials;
  impl_->materials.resize(mesh.triangles.size(), 0);
  if (build == Build::fast) {
    rtcSetSceneBuildQuality(impl_->scene, RTC_BUILD_QUALITY_LOW);
    rtcSetGeometryBuildQuality(geom, RTC_BUILD_QUALITY_LOW);
  }
  rtcCommitGeometry(geom);
  rtcAttachGeometry(impl_->scene, geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(impl_->scene);
  if (rtcGetDeviceError(impl_->device) != RTC_ERROR_NONE) fail("Embree failed to build the scene");
}

Scene::~Scene() = default;

size_t Scene::triangle_count() const { return impl_->materials.size(); }

namespace {
void fill_ray(RTCRay& r, const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_max) {
  r.org_x = float(o.x());
  r.org_y = float(o.y());
  r.org_z = float(o.z());
  r.dir_x = float(d.x());
  r.dir_y = float(d.y());
  r.dir_z = float(d.z());
  r.tnear = 0.0f;
  r.tfar = std::isfinite(t_max) ? float(t_max) : std::numeric_limits<float>::infinity();
  r.time = 0.0f;
  r.mask = 0xFFFFFFFFu;
  r.id = 0;
  r.flags = 0;
}
}  // namespace

Hit Scene::hit_of(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, unsigned geom_id, float t,
                  unsigned triangle) const {
  Hit h;
  if (geom_id == RTC_INVALID_GEOMETRY_ID) return h;
  h.hit = true;
  h.t = t;
  h.point = origin + h.t * direction;
  h.triangle = triangle;
  h.material = impl_->materials[h.triangle];
  h.normal = impl_->normals[h.triangle];
  if (h.normal.cast<double>().dot(direction) > 0) h.normal = -h.normal;
  return h;
}

Hit Scene::intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double t_max) const {
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRayHit rh;
  fill_ray(rh.ray, origin, direction, t_max);
  rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
  rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
  rtcIntersect1(impl_->scene, &ctx, &rh);
  return hit_of(origin, direction, rh.hit.geomID, rh.ray.tfar, rh.hit.primID);
}

void Scene::intersect_packet(const Eigen::Vector3d& origin, const Eigen::Vector3d* directions, int count,
                             Hit* hits) const {
  if (count < 0 || count > kPacket) fail("a ray packet holds at most 8 rays");
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  ctx.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  alignas(32) int valid[kPacket];
  alignas(32) RTCRayHit8 rh;
  for (int i = 0; i < kPacket; ++i) {
    valid[i] = i < count ? -1 : 0;
    const Eigen::Vector3d& d = directions[i < count ? i : 0];
    rh.ray.org_x[i] = float(origin.x());
    rh.ray.org_y[i] = float(origin.y());
    rh.ray.org_z[i] = float(origin.z());
    rh.ray.dir_x[i] = float(d.x());
    rh.ray.dir_y[i] = float(d.y());
    rh.ray.dir_z[i] = float(d.z());
    rh.ray.tnear[i] = 0.0f;
    rh.ray.tfar[i] = std::numeric_limits<float>::infinity();
    rh.ray.time[i] = 0.0f;
    rh.ray.mask[i] = 0xFFFFFFFFu;
    rh.ray.id[i] = unsigned(i);
    rh.ray.flags[i] = 0;
    rh.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0][i] = RTC_INVALID_GEOMETRY_ID;
  }
  rtcIntersect8(valid, impl_->scene, &ctx, &rh);
  for (int i = 0; i < count; ++i) hits[i] = hit_of(origin, directions[i], rh.hit.geomID[i], rh.ray.tfar[i], rh.hit.primID[i]);
}

bool Scene::occluded(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, double t_max) const {
  RTCIntersectContext ctx;
  rtcInitIntersectContext(&ctx);
  RTCRay r;
  fill_ray(r, origin, direction, t_max);
  rtcOccluded1(impl_->scene, &ctx, &r);
  return r.tfar < 0;  // Embree sets tfar = -inf on a hit
}

}  // namespace skyreg::raycast
