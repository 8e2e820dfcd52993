#include "skyreg/match/reference_surface.hpp"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"

namespace skyreg::match {

namespace {
// Bilinear colour of an 8-bit BGR image at a fractional pixel, clamped to the border (per pixel of
// a rendering: cv::remap would need the whole map first, and getRectSubPix allocates per call).
cv::Vec3b bilinear(const cv::Mat& img, float x, float y) {
  x = std::clamp(x, 0.0f, float(img.cols - 1));
  y = std::clamp(y, 0.0f, float(img.rows - 1));
  const int x0 = std::min(int(x), std::max(img.cols - 2, 0)), y0 = std::min(int(y), std::max(img.rows - 2, 0));
  const int x1 = std::min(x0 + 1, img.cols - 1), y1 = std::min(y0 + 1, img.rows - 1);
  const float fx = x - float(x0), fy = y - float(y0);
  const cv::Vec3b &a = img.at<cv::Vec3b>(y0, x0), &b = img.at<cv::Vec3b>(y0, x1), &c = img.at<cv::Vec3b>(y1, x0),
                  &d = img.at<cv::Vec3b>(y1, x1);
  cv::Vec3b out;
  for (int k = 0; k < 3; ++k)
    out[k] = cv::saturate_cast<uint8_t>((1 - fy) * ((1 - fx) * a[k] + fx * b[k]) + fy * ((1 - fx) * c[k] + fx * d[k]));
  return out;
}
}  // namespace

geo::EnuFrame reference_local_frame(const recon::GeoReference& ref) {
  auto c = ref.ecef_at((ref.width() - 1) / 2.0, (ref.height() - 1) / 2.0);
  if (!c)
    for (size_t i = 0; i < ref.ecef.size() && !c; ++i)
      if (ref.valid.data[i]) c = ref.ecef.data[i];
  if (!c) fail("the reference has no known surface point");
  return geo::EnuFrame(ref.earth.to_geodetic(*c), ref.earth);
}

Eigen::Vector3d LocalCamera::ray(double u, double v) const {
  return (cam_to_local * (K.inverse() * Eigen::Vector3d(u, v, 1))).normalized();
}

ReferenceSurface::ReferenceSurface(const recon::GeoReference& ref, const geo::EnuFrame& frame)
    : ref_(ref), frame_(frame) {
  if (ref.bgr.type() != CV_8UC3 || ref.bgr.cols != ref.width() || ref.bgr.rows != ref.height())
    fail("the reference image must be 8-bit colour of its surface's size (" + std::to_string(ref.width()) + "x" +
         std::to_string(ref.height()) + ")");
  // Two triangles per 2x2 cell of known points. On a tile's DSM a long edge is a wall (the surface
  // is 2.5D, so the cells are bridged); on a perspective view's depth map it is an occlusion
  // boundary, so cells spanning a depth jump over 30 m are left open.
  Raster<int64_t> id(ref.height(), ref.width(), -1);
  const size_t cells = size_t(ref.width()) * size_t(ref.height());
  mesh_.vertices.reserve(cells);
  pixel_.reserve(cells);
  mesh_.triangles.reserve(2 * cells);
  mesh_.materials.reserve(2 * cells);
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u)
      if (ref.valid(v, u)) {
        id(v, u) = mesh_.add_vertex(frame.ecef_to_enu(ref.ecef(v, u)).cast<float>());
        pixel_.emplace_back(float(u), float(v));
      }
  const bool two_and_a_half_d = ref.grid.has_value();
  auto edge_ok = [&](int64_t a, int64_t b) {
    return two_and_a_half_d || (mesh_.vertices[size_t(a)] - mesh_.vertices[size_t(b)]).norm() < 30.0f;
  };
  for (int v = 0; v + 1 < ref.height(); ++v)
    for (int u = 0; u + 1 < ref.width(); ++u) {
      const int64_t a = id(v, u), b = id(v, u + 1), c = id(v + 1, u + 1), d = id(v + 1, u);
      if (a < 0 || b < 0 || c < 0 || d < 0) continue;
      if (edge_ok(a, b) && edge_ok(b, c) && edge_ok(a, c)) mesh_.add_triangle(uint32_t(a), uint32_t(b), uint32_t(c), 0);
      if (edge_ok(a, c) && edge_ok(c, d) && edge_ok(a, d)) mesh_.add_triangle(uint32_t(a), uint32_t(c), uint32_t(d), 0);
    }
  if (mesh_.triangle_count() == 0) fail("the reference has no known surface to ray-cast onto");
  scene_ = std::make_unique<raycast::Scene>(mesh_, raycast::Scene::Build::fast);
}

std::optional<Eigen::Vector3d> ReferenceSurface::point_at(const LocalCamera& cam, double u, double v) const {
  const raycast::Hit h = scene_->intersect(cam.centre, cam.ray(u, v));
  if (!h.hit) return std::nullopt;
  return h.point;
}

std::optional<Eigen::Vector2f> ReferenceSurface::reference_pixel(const raycast::Hit& h) const {
  if (!h.hit) return std::nullopt;
  // Barycentric interpolation of the hit triangle's vertex pixels.
  const Eigen::Vector3i& t = mesh_.triangles[h.triangle];
  const Eigen::Vector3d a = mesh_.vertices[size_t(t[0])].cast<double>(), b = mesh_.vertices[size_t(t[1])].cast<double>(),
                        c = mesh_.vertices[size_t(t[2])].cast<double>();
  const Eigen::Vector3d n = (b - a).cross(c - a);
  const double area = n.squaredNorm();
  if (!(area > 0)) return std::nullopt;
  const double wb = (h.point - a).cross(c - a).dot(n) / area, wc = (b - a).cross(h.point - a).dot(n) / area;
  return Eigen::Vector2f(pixel_[size_t(t[0])] * float(1 - wb - wc) + pixel_[size_t(t[1])] * float(wb) +
                         pixel_[size_t(t[2])] * float(wc));
}

double ReferenceSurface::reference_px_per_pixel(const LocalCamera& cam) const {
  constexpr int kColumns = 32, kRows = 24;  // pixel pairs probed
  std::vector<float> steps;
  for (int r = 0; r < kRows; ++r)
    for (int k = 0; k < kColumns; ++k) {
      const double u = (k + 0.5) * (cam.width - 1) / kColumns, v = (r + 0.5) * (cam.height - 1) / kRows;
      const auto a = reference_pixel(scene_->intersect(cam.centre, cam.ray(u, v)));
      const auto b = reference_pixel(scene_->intersect(cam.centre, cam.ray(u + 1, v)));
      if (a && b) steps.push_back((*b - *a).norm());
    }
  if (steps.empty()) return 0;
  std::nth_element(steps.begin(), steps.begin() + steps.size() / 2, steps.end());
  return steps[steps.size() / 2];
}

void ReferenceSurface::cast_pixels(const LocalCamera& cam,
                                   const std::function<void(int, int, const raycast::Hit&)>& on_hit) const {
  const Eigen::Matrix3d Kinv = cam.K.inverse();
  parallel_for_each_index(size_t(cam.height), default_thread_count(), [&](size_t row) {
    const int v = int(row);
    Eigen::Vector3d d[raycast::Scene::kPacket];
    raycast::Hit hits[raycast::Scene::kPacket];
    for (int u0 = 0; u0 < cam.width; u0 += raycast::Scene::kPacket) {
      const int n = std::min(raycast::Scene::kPacket, cam.width - u0);
      for (int i = 0; i < n; ++i) d[i] = (cam.cam_to_local * (Kinv * Eigen::Vector3d(u0 + i, v, 1))).normalized();
      scene_->intersect_packet(cam.centre, d, n, hits);
      for (int i = 0; i < n; ++i)
        if (hits[i].hit) on_hit(u0 + i, v, hits[i]);
    }
  });
}

SurfaceView ReferenceSurface::render(const LocalCamera& cam) const {
  SurfaceView out;
  out.bgr = cv::Mat(cam.height, cam.width, CV_8UC3, cv::Scalar::all(0));
  out.mask = cv::Mat(cam.height, cam.width, CV_8U, cv::Scalar(0));
  cast_pixels(cam, [&](int u, int v, const raycast::Hit& h) {
    const auto p = reference_pixel(h);
    if (!p) return;
    out.bgr.at<cv::Vec3b>(v, u) = bilinear(ref_.bgr, p->x(), p->y());
    out.mask.at<uint8_t>(v, u) = 255;
  });
  return out;
}

}  // namespace skyreg::match
