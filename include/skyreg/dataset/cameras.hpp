#pragma once
// Query cameras for `skyreg build`: the attitude convention, camera files (CSV or JSON) and lists of
// GPS ground points for the urban protocol.
#include <string>
#include <vector>

#include <Eigen/Core>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/geo/earth_model.hpp"

namespace skyreg::dataset {

// Camera axes (OpenCV: x right, y down, z forward) as the columns of a matrix in a local east-north-up
// frame. yaw: heading of the optical axis in degrees clockwise from north; pitch: degrees below the
// horizon (45 in the paper's urban protocol, 90 looks straight down with north at the image top);
// roll: about the optical axis, positive lowers the image's right side.
Eigen::Matrix3d attitude_to_enu(double yaw_deg, double pitch_deg, double roll_deg);

// A camera at `position` (height in metres on `earth`) with that attitude in the ENU frame there:
// fy = (H/2)/tan(fov/2), fx = fy, principal point at the image centre ((W-1)/2, (H-1)/2 with pixel
// u the centre of column u), as the protocol's cameras and the docs' example have it.
camera::PinholeCamera camera_from_attitude(const geo::Geodetic& position, double yaw_deg, double pitch_deg,
                                           double roll_deg, double fov_vertical_deg, int width, int height,
                                           const geo::EarthModel& earth);

struct QueryCamera {
  std::string name;  // unique; a drone image with this file stem is paired with the camera
  std::string tile;  // the stem of the tile it belongs to, when the file says; else the tile under the camera
  camera::PinholeCamera camera;
};

// A camera file:
//  - CSV (plain comma-separated fields, no quoting; '#' starts a comment line) with a header naming
//    the columns: name, lat, lon, alt, yaw, pitch, roll, fov (vertical, degrees) and optionally
//    width, height, tile. Names default to camera_NNN (row order), roll to 0.
//  - JSON (.json): an array, or {"cameras": [...]}, of objects with the same keys, or with "cam2world"
//    (4x4 camera-to-ECEF on `earth`, OpenCV axes; nested rows or 16 numbers row-major) and "K" (3x3)
//    in place of lat..fov.
// Sizes default to default_width x default_height. Malformed entries throw "path:line: problem".
std::vector<QueryCamera> read_camera_file(const std::string& path, const geo::EarthModel& earth, int default_width,
                                          int default_height);

// Ground points: a CSV whose header names lat/latitude and lon/lng/longitude columns (others are
// ignored), or two unnamed columns lat, lon. Heights are not read (the surface gives them).
std::vector<geo::Geodetic> read_points_csv(const std::string& path);

}  // namespace skyreg::dataset
