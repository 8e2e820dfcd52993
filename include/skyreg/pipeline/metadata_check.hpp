#pragma once
// A registration's camera against what the photo says about itself: its GPS position, its focal
// length and its camera's heading (EXIF/XMP). A camera far from all three is a sign that one of
// them is wrong: the registration (a view that matched another place, or a wrong focal) or the
// metadata (a yaw of another frame, a resized copy); either way the result is not to be trusted as is.
#include <optional>
#include <string>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "skyreg/geo/earth_model.hpp"
#include "skyreg/io/drone_metadata.hpp"

namespace skyreg::pipeline {

// Beyond these the camera and the metadata disagree: no drone GPS is 50 m off (a few metres is
// usual), a focal from EXIF within 25% (the 35 mm equivalent is rounded to a millimetre), a gimbal
// yaw within 45 deg (pnp-dem's own heading prior allows 30).
constexpr double kGpsOffsetBeyondM = 50, kFocalRatioBeyond = 1.25, kHeadingBeyondDeg = 45;

// A registration's camera (summary.json cam2world_colmajor, ECEF on `earth`, OpenCV axes) where it
// is: its centre, and its right, down and forward axes in the East-North-Up frame there. nullopt
// without a pose.
struct CameraInEnu {
  geo::Geodetic at;
  Eigen::Vector3d right, down, forward;
};
std::optional<CameraInEnu> camera_in_enu(const nlohmann::json& summary, const geo::EarthModel& earth);

// `summary`: a registration's summary.json with its camera (focal_px, cam2world_colmajor in ECEF on
// `earth`); `width` x `height` the photo's pixels. Returns what summary.json calls metadata_check:
// gps_offset_m (horizontal), focal_ratio (the camera's over the metadata's), heading_difference_deg
// (signed, the camera's minus the metadata's), each with where the metadata's value came from; an
// empty object when there is no camera or no metadata. No focal for a view within 20 deg of straight
// down (over flat ground its focal and height trade off), no heading for a camera rolled on its side. `disagreement` says what is beyond the
// limits above ("" when nothing).
nlohmann::json check_against_metadata(const nlohmann::json& summary, const io::DroneMetadata& m, int width, int height,
                                      const geo::EarthModel& earth, std::string& disagreement);

}  // namespace skyreg::pipeline
