#include "skyreg/pipeline/metadata_check.hpp"

#include <cmath>
#include <cstdio>
#include <vector>

#include <Eigen/Core>

#include "skyreg/geo/distance.hpp"
#include "skyreg/geo/enu.hpp"

namespace skyreg::pipeline {

std::optional<CameraInEnu> camera_in_enu(const nlohmann::json& summary, const geo::EarthModel& earth) {
  if (!summary.contains("cam2world_colmajor")) return std::nullopt;
  const std::vector<double> p = summary["cam2world_colmajor"].get<std::vector<double>>();
  if (p.size() != 16) return std::nullopt;
  CameraInEnu c;
  c.at = earth.to_geodetic(Eigen::Vector3d(p[12], p[13], p[14]));
  const Eigen::Matrix3d to_enu = geo::EnuFrame(c.at, earth).enu_to_ecef_rotation().transpose();
  c.right = to_enu * Eigen::Vector3d(p[0], p[1], p[2]);
  c.down = to_enu * Eigen::Vector3d(p[4], p[5], p[6]);
  c.forward = to_enu * Eigen::Vector3d(p[8], p[9], p[10]);
  return c;
}

nlohmann::json check_against_metadata(const nlohmann::json& summary, const io::DroneMetadata& m, int width, int height,
                                      const geo::EarthModel& earth, std::string& disagreement) {
  disagreement.clear();
  nlohmann::json out = nlohmann::json::object();
  const std::optional<CameraInEnu> camera = camera_in_enu(summary, earth);
  if (!camera || !summary.contains("focal_px")) return out;
  const geo::Geodetic& at = camera->at;
  const auto add = [&](const std::string& what) { disagreement += (disagreement.empty() ? "" : "; ") + what; };
  char b[160];
  if (m.lat_deg && m.lon_deg) {
    const double d = geo::haversine_m(at.lat_deg, at.lon_deg, *m.lat_deg, *m.lon_deg);
    out["gps_offset_m"] = d;
    out["gps_from"] = m.position_from;
    if (d > kGpsOffsetBeyondM) {
      std::snprintf(b, sizeof b, "the camera is %.0f m from the photo's GPS (%s)", d, m.position_from.c_str());
      add(b);
    }
  }
  // A view near straight down over near-flat ground fixes only focal over height, so its focal is not
  // the camera's to compare (an oblique one's foreshortening fixes it).
  const bool near_nadir = -camera->forward.z() > std::sin(70 * M_PI / 180);
  std::string how;
  if (const auto f = m.focal_px(width, height, &how); f && !near_nadir) {
    const double ratio = summary["focal_px"].get<double>() / *f;
    out["focal_ratio"] = ratio;
    out["focal_from"] = how;
    if (ratio > kFocalRatioBeyond || ratio < 1 / kFocalRatioBeyond) {
      std::snprintf(b, sizeof b, "its focal is %.2fx the photo's (%.0f px from %s)", ratio, *f, how.c_str());
      add(b);
    }
  }
  // The heading of the image's top (the forward axis plus the image's up, so that a view straight
  // down has one too) against the yaw; not where the pixels were turned after the photo was taken,
  // nor for a camera rolled on its side (a gimbal turned for portrait photos): its yaw is not its top's.
  const auto h = m.heading_deg();
  if (h && !m.rolled_on_side() && !m.turned_against_exif_size(width, height)) {
    const Eigen::Vector3d top = camera->forward - camera->down;
    if (std::hypot(top.x(), top.y()) > 1e-6) {
      const double heading = std::atan2(top.x(), top.y()) * 180 / M_PI;
      const double diff = std::remainder(heading - *h, 360.0);
      out["heading_difference_deg"] = diff;
      out["heading_from"] = m.orientation_from;
      if (std::abs(diff) > kHeadingBeyondDeg) {
        std::snprintf(b, sizeof b, "it faces %.0f deg from the photo's yaw (%s)", diff, m.orientation_from.c_str());
        add(b);
      }
    }
  }
  return out;
}

}  // namespace skyreg::pipeline
