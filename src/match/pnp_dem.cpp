#include "skyreg/match/pnp_dem.hpp"

#include <Eigen/LU>
#include <cmath>
#include <opencv2/calib3d.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/parallel.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/raycast/scene.hpp"

namespace skyreg::match {

namespace {
// A local ENU frame at the reference centre keeps coordinates small for OpenCV and Embree.
geo::EnuFrame local_frame(const recon::GeoReference& ref) {
  auto c = ref.ecef_at((ref.width() - 1) / 2.0, (ref.height() - 1) / 2.0);
  if (!c)
    for (size_t i = 0; i < ref.ecef.size() && !c; ++i)
      if (ref.valid.data[i]) c = ref.ecef.data[i];
  if (!c) fail("the reference has no known surface point");
  return geo::EnuFrame(ref.earth.to_geodetic(*c), ref.earth);
}

cv::Matx33d intrinsics(double f, int w, int h) { return {f, 0, w / 2.0, 0, f, h / 2.0, 0, 0, 1}; }
}  // namespace

PnpResult estimate_pnp_unknown_focal(const cv::Mat& query, const recon::GeoReference& ref, const MatchOptions& o) {
  PnpResult r;
  const Matches mt = match_features(query, ref.bgr, o);
  r.query_keypoints = mt.query_keypoints;
  r.ref_keypoints = mt.ref_keypoints;
  r.matches = int(mt.query.size());
  const geo::EnuFrame frame = local_frame(ref);
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (size_t i = 0; i < mt.query.size(); ++i) {
    const auto e = ref.ecef_at(mt.ref[i].x, mt.ref[i].y);
    if (!e) continue;
    const Eigen::Vector3d p = frame.ecef_to_enu(*e);
    obj.emplace_back(p.x(), p.y(), p.z());
    img.emplace_back(mt.query[i].x, mt.query[i].y);
  }
  r.lifted = int(obj.size());
  if (obj.size() < size_t(std::max(6, o.min_inliers))) {
    r.failure = "too few matches with a known 3D point (" + std::to_string(obj.size()) + " of " +
                std::to_string(r.matches) + ")";
    return r;
  }
  const int W = query.cols, H = query.rows;
  int best_inliers = -1;
  double best_f = 0;
  cv::Mat best_r, best_t, best_inl;
  for (int k = 0; k < 24; ++k) {
    const double f = W * 0.3 * std::pow(10.0, k / 23.0);  // 0.3 W .. 3 W
    cv::Mat rvec, tvec, inl;
    // Minimal 3-point samples: with ~80% wrong matches (the modality gap) a 4-point solver rarely
    // draws a clean sample.
    if (!cv::solvePnPRansac(obj, img, intrinsics(f, W, H), cv::noArray(), rvec, tvec, false, 3000, float(o.ransac_px),
                            0.9999, inl, cv::SOLVEPNP_AP3P))
      continue;
    // Reprojection ignores the sign of depth: keep only cameras that see their inliers in front.
    cv::Mat Rm;
    cv::Rodrigues(rvec, Rm);
    int in_front = 0;
    for (int j = 0; j < inl.rows; ++j) {
      const cv::Point3d& X = obj[size_t(inl.at<int>(j))];
      const cv::Mat Xc = Rm * (cv::Mat_<double>(3, 1) << X.x, X.y, X.z) + tvec;
      in_front += Xc.at<double>(2) > 0;
    }
    if (in_front < inl.rows * 9 / 10) continue;
    if (inl.rows > best_inliers) {
      best_inliers = inl.rows;
      best_f = f;
      best_r = rvec;
      best_t = tvec;
      best_inl = inl;
    }
  }
  if (best_inliers < o.min_inliers) {
    r.failure = "no camera with at least " + std::to_string(o.min_inliers) + " PnP inliers (best " +
                std::to_string(std::max(0, best_inliers)) + ")";
    return r;
  }
  std::vector<cv::Point3f> oi;
  std::vector<cv::Point2f> ii;
  for (int j = 0; j < best_inl.rows; ++j) {
    const int i = best_inl.at<int>(j);
    oi.emplace_back(float(obj[size_t(i)].x), float(obj[size_t(i)].y), float(obj[size_t(i)].z));
    ii.emplace_back(float(img[size_t(i)].x), float(img[size_t(i)].y));
  }
  cv::Mat K(intrinsics(best_f, W, H)), dist = cv::Mat::zeros(5, 1, CV_64F);
  std::vector<cv::Mat> rv{best_r}, tv{best_t};
  const int flags = cv::CALIB_USE_INTRINSIC_GUESS | cv::CALIB_FIX_PRINCIPAL_POINT | cv::CALIB_FIX_ASPECT_RATIO |
                    cv::CALIB_ZERO_TANGENT_DIST | cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_FIX_K3 |
                    cv::CALIB_USE_EXTRINSIC_GUESS;
  try {
    r.reprojection_px = cv::calibrateCamera(std::vector<std::vector<cv::Point3f>>{oi}, std::vector<std::vector<cv::Point2f>>{ii},
                                            cv::Size(W, H), K, dist, rv, tv, flags);
  } catch (const cv::Exception&) {
    K = cv::Mat(intrinsics(best_f, W, H));  // keep the grid estimate when refinement is not possible
    rv = {best_r};
    tv = {best_t};
  }
  cv::Mat Rw2c;
  cv::Rodrigues(rv[0], Rw2c);
  Eigen::Matrix3d R;
  Eigen::Vector3d t;
  for (int a = 0; a < 3; ++a) {
    t[a] = tv[0].at<double>(a);
    for (int b = 0; b < 3; ++b) R(a, b) = Rw2c.at<double>(a, b);
  }
  const Eigen::Vector3d c_enu = -R.transpose() * t;
  r.camera.width = W;
  r.camera.height = H;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) r.camera.K(a, b) = K.at<double>(a, b);
  r.camera.cam2world.setIdentity();
  r.camera.cam2world.topLeftCorner<3, 3>() = frame.enu_to_ecef_rotation() * R.transpose();
  r.camera.cam2world.topRightCorner<3, 1>() = frame.enu_to_ecef(c_enu);
  r.inliers = best_inliers;
  r.ok = true;
  return r;
}

io::LatLonMap raycast_onto_reference(const camera::PinholeCamera& cam, const recon::GeoReference& ref) {
  const geo::EnuFrame frame = local_frame(ref);
  // The reference surface as a mesh: two triangles per 2x2 cell of known points; cells spanning a
  // depth jump (edges over 30 m) are left open rather than bridged.
  raycast::TriangleMesh mesh;
  Raster<int64_t> id(ref.height(), ref.width(), -1);
  for (int v = 0; v < ref.height(); ++v)
    for (int u = 0; u < ref.width(); ++u)
      if (ref.valid(v, u)) id(v, u) = mesh.add_vertex(frame.ecef_to_enu(ref.ecef(v, u)).cast<float>());
  auto edge_ok = [&](int64_t a, int64_t b) { return (mesh.vertices[size_t(a)] - mesh.vertices[size_t(b)]).norm() < 30.0f; };
  for (int v = 0; v + 1 < ref.height(); ++v)
    for (int u = 0; u + 1 < ref.width(); ++u) {
      const int64_t a = id(v, u), b = id(v, u + 1), c = id(v + 1, u + 1), d = id(v + 1, u);
      if (a < 0 || b < 0 || c < 0 || d < 0) continue;
      if (edge_ok(a, b) && edge_ok(b, c) && edge_ok(a, c)) mesh.add_triangle(uint32_t(a), uint32_t(b), uint32_t(c), 0);
      if (edge_ok(a, c) && edge_ok(c, d) && edge_ok(a, d)) mesh.add_triangle(uint32_t(a), uint32_t(c), uint32_t(d), 0);
    }
  const raycast::Scene scene(mesh);
  io::LatLonMap m = io::LatLonMap::unknown(cam.width, cam.height);
  const Eigen::Matrix3d R = frame.enu_to_ecef_rotation().transpose() * cam.rotation();
  const Eigen::Vector3d c = frame.ecef_to_enu(cam.center());
  const Eigen::Matrix3d Kinv = cam.K.inverse();
  parallel_for_each_index(size_t(cam.height), default_thread_count(), [&](size_t row) {
    const int v = int(row);
    for (int u = 0; u < cam.width; ++u) {
      const Eigen::Vector3d d = (R * (Kinv * Eigen::Vector3d(u, v, 1))).normalized();
      const raycast::Hit h = scene.intersect(c, d);
      if (!h.hit) continue;
      const geo::Geodetic g = ref.earth.to_geodetic(frame.enu_to_ecef(h.point));
      m.lat(v, u) = g.lat_deg;
      m.lon(v, u) = g.lon_deg;
      m.alt(v, u) = g.alt_m;
      m.valid(v, u) = 1;
    }
  });
  return m;
}

}  // namespace skyreg::match
