#pragma once
// The reference's surface (DEM or depth) as a triangle mesh whose vertices remember their reference
// pixel: rays from any camera find the surface point they see and the reference colour draped there.
// pnp-dem uses it to see the reference from a candidate query camera (so matching no longer has to
// bridge the nadir-to-oblique viewpoint gap) and to ray-cast every query pixel at the end.
#include <functional>
#include <memory>
#include <optional>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "skyreg/geo/enu.hpp"
#include "skyreg/raycast/scene.hpp"
#include "skyreg/recon/reference.hpp"

namespace skyreg::match {

// A pinhole camera in the surface's local ENU frame.
struct LocalCamera {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d cam_to_local = Eigen::Matrix3d::Identity();  // columns: camera x, y, z axes
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  int width = 0, height = 0;
  Eigen::Vector3d ray(double u, double v) const;  // unit direction through pixel (u, v)
};

struct SurfaceView {
  cv::Mat bgr;   // the reference's colours seen from the camera; black where nothing is hit
  cv::Mat mask;  // 255 where a ray hit the surface
};

// A local ENU frame at the reference's centre (or its first known point), which keeps coordinates
// small for OpenCV and Embree. Throws skyreg::Error when the reference has no known surface point.
geo::EnuFrame reference_local_frame(const recon::GeoReference& ref);

class ReferenceSurface {
 public:
  // Throws skyreg::Error when the reference has no known surface point, or its image is not 8-bit
  // colour of the raster's size. Keeps a reference to `ref`.
  ReferenceSurface(const recon::GeoReference& ref, const geo::EnuFrame& frame);
  explicit ReferenceSurface(const recon::GeoReference& ref) : ReferenceSurface(ref, reference_local_frame(ref)) {}
  // Temporaries, const or not, would be gone before the surface (const&& binds every rvalue).
  ReferenceSurface(const recon::GeoReference&&, const geo::EnuFrame&) = delete;
  explicit ReferenceSurface(const recon::GeoReference&&) = delete;

  const recon::GeoReference& reference() const { return ref_; }
  const geo::EnuFrame& frame() const { return frame_; }  // the local frame its points are in

  // The surface point (local ENU) seen through pixel (u, v), if any.
  std::optional<Eigen::Vector3d> point_at(const LocalCamera& cam, double u, double v) const;
  // The reference image draped on the surface, seen from `cam` (bilinear colours).
  SurfaceView render(const LocalCamera& cam) const;
  // on_hit(u, v, hit) for every pixel of `cam` whose ray hits the surface: rows in parallel (so
  // on_hit must only write its own pixel's data), each row's rays in Embree packets.
  void cast_pixels(const LocalCamera& cam, const std::function<void(int, int, const raycast::Hit&)>& on_hit) const;
  // How many reference pixels one pixel of `cam` spans: the median distance, in reference pixels,
  // between the hits of horizontally neighbouring pixels, probed on a 32 x 24 grid (under 1: the
  // reference magnified; 0: nothing hit).
  double reference_px_per_pixel(const LocalCamera& cam) const;
  const raycast::Scene& scene() const { return *scene_; }

 private:
  const recon::GeoReference& ref_;
  geo::EnuFrame frame_;
  raycast::TriangleMesh mesh_;
  std::vector<Eigen::Vector2f> pixel_;  // per vertex: its reference pixel
  std::unique_ptr<raycast::Scene> scene_;
  std::optional<Eigen::Vector2f> reference_pixel(const raycast::Hit& h) const;  // of a hit; none for a miss
};

}  // namespace skyreg::match
