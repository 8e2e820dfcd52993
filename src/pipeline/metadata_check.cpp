#include "skyreg/pipeline/metadata_check.hpp"

#include <cmath>
#include <cstdio>
#include <vector>

#include <Eigen/Core>

#include "skyreg/geo/distance.hpp"
#include "skyreg/geo/enu.hpp"

namespace skyreg::pipeline {

nlohmann::json check_against_metadata(const nlohmann::json& summary, const io::DroneMetadata& m, int width, int height,
                                      const geo::EarthModel& earth, std::string& disagreement) {
  disagreement.clear();
  nlohmann::json out = nlohmann::json::object();
  if (!summary.contains("cam2world_colmajor") || !summary.contains("focal_px")) return out;
  const std::vector<double> pose = summary["cam2world_colmajor"].get<std::vector<double>>();
  if (pose.size() != 16) return out;
  const Eigen::Vector3d centre(pose[12], pose[13], pose[14]);
  const geo::Geodetic at = earth.to_geodetic(centre);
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
  const geo::EnuFrame enu(at, earth);
  const Eigen::Matrix3d to_enu = enu.enu_to_ecef_rotation().transpose();
  const Eigen::Vector3d forward = to_enu * Eigen::Vector3d(pose[8], pose[9], pose[10]);
  const bool near_nadir = -forward.z() > std::sin(70 * M_PI / 180);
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
  const bool rolled = m.gimbal_roll_deg && std::abs(*m.gimbal_roll_deg) > 45;
  if (h && !rolled && !m.turned_against_exif_size(width, height)) {
    const Eigen::Vector3d y(pose[4], pose[5], pose[6]), z(pose[8], pose[9], pose[10]);
    const Eigen::Vector3d top = to_enu * (z - y);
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
