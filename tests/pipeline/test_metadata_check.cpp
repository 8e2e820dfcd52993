// A registration's camera against the photo's own GPS, focal and yaw (pipeline/metadata_check.hpp).
#include <gtest/gtest.h>

#include <cmath>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "skyreg/geo/distance.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/pipeline/metadata_check.hpp"

using namespace skyreg;

namespace {
// summary.json's camera: at `lat`, `lon`, 120 m up, facing `heading` clockwise from north with the
// pitch given (-90 straight down), OpenCV axes, focal `f`.
nlohmann::json camera_summary(double lat, double lon, double heading_deg, double pitch_deg, double f,
                              const geo::EarthModel& earth) {
  const geo::EnuFrame enu({lat, lon, 120}, earth);
  const double h = heading_deg * M_PI / 180, p = pitch_deg * M_PI / 180;
  const Eigen::Vector3d z(std::sin(h) * std::cos(p), std::cos(h) * std::cos(p), std::sin(p));  // forward
  const Eigen::Vector3d x(std::cos(h), -std::sin(h), 0);                                        // right
  const Eigen::Vector3d y = z.cross(x);                                                         // down
  const Eigen::Matrix3d R = enu.enu_to_ecef_rotation();
  std::vector<double> pose(16, 0.0);
  const Eigen::Vector3d cols[3] = {R * x, R * y, R * z};
  for (int c = 0; c < 3; ++c)
    for (int r = 0; r < 3; ++r) pose[size_t(4 * c + r)] = cols[c][r];
  for (int r = 0; r < 3; ++r) pose[size_t(12 + r)] = enu.origin_ecef()[r];
  pose[15] = 1;
  return {{"focal_px", f}, {"cam2world_colmajor", pose}};
}

io::DroneMetadata photo(double lat, double lon, double yaw, double focal_35mm) {
  io::DroneMetadata m;
  m.lat_deg = lat;
  m.lon_deg = lon;
  m.position_from = "EXIF GPS";
  m.gimbal_yaw_deg = yaw;
  m.gimbal_pitch_deg = -45;
  m.orientation_from = "XMP drone-dji (gimbal)";
  m.focal_35mm = focal_35mm;
  return m;
}
}  // namespace

TEST(MetadataCheck, AgreesWithTheMetadataOfTheSameCameraAndSaysHowFarItIsOtherwise) {
  for (const geo::EarthModel& earth : {geo::EarthModel::sphere(), geo::EarthModel::wgs84()}) {
    SCOPED_TRACE(earth.name());
    const double lat = 47.6, lon = -122.33;
    // 1000 x 750 px; a 24 mm equivalent over the 35 mm frame's diagonal: f = 24 / 43.27 * 1250 px.
    const double f = 24 / std::hypot(36.0, 24.0) * 1250;
    for (const double pitch : {-45.0, -90.0}) {  // straight down, the image's top still has a heading
      std::string why;
      const nlohmann::json same = pipeline::check_against_metadata(camera_summary(lat, lon, 200, pitch, f, earth),
                                                                   photo(lat, lon, -160, 24), 1000, 750, earth, why);
      EXPECT_EQ(why, "");
      EXPECT_LT(same["gps_offset_m"].get<double>(), 0.01);
      if (pitch == -90)  // straight down: focal and height trade off over flat ground, not compared
        EXPECT_FALSE(same.contains("focal_ratio"));
      else
        EXPECT_NEAR(same["focal_ratio"].get<double>(), 1.0, 1e-6);
      EXPECT_NEAR(same["heading_difference_deg"].get<double>(), 0.0, 1e-6) << pitch;
      EXPECT_EQ(same["heading_from"], "XMP drone-dji (gimbal)");
    }
    // 100 m north of the GPS, a focal 1.5x, facing 60 degrees clockwise of the yaw: all three said.
    const double north = 100 / geo::kSkyRegEarthRadiusM * 180 / M_PI;
    std::string why;
    const nlohmann::json off = pipeline::check_against_metadata(camera_summary(lat + north, lon, 80, -45, 1.5 * f, earth),
                                                                photo(lat, lon, 20, 24), 1000, 750, earth, why);
    EXPECT_NEAR(off["gps_offset_m"].get<double>(), 100, 1.0);
    EXPECT_NEAR(off["focal_ratio"].get<double>(), 1.5, 1e-6);
    EXPECT_NEAR(off["heading_difference_deg"].get<double>(), 60, 1e-6);
    EXPECT_NE(why.find("the camera is 100 m from the photo's GPS (EXIF GPS)"), std::string::npos) << why;
    EXPECT_NE(why.find("its focal is 1.50x the photo's"), std::string::npos) << why;
    EXPECT_NE(why.find("it faces 60 deg from the photo's yaw"), std::string::npos) << why;
    // Within the limits: nothing said. A camera on its side (portrait gimbal): its yaw is not its top's.
    io::DroneMetadata rolled = photo(lat, lon, 20, 24);
    rolled.gimbal_roll_deg = 90;
    pipeline::check_against_metadata(camera_summary(lat + north / 4, lon, 50, -45, 1.2 * f, earth), rolled, 1000, 750,
                                     earth, why);
    EXPECT_EQ(why, "");
    // No metadata, or no camera: nothing to compare.
    EXPECT_TRUE(pipeline::check_against_metadata(camera_summary(lat, lon, 0, -45, f, earth), io::DroneMetadata{}, 1000,
                                                 750, earth, why).empty());
    EXPECT_TRUE(pipeline::check_against_metadata({{"ok", true}}, photo(lat, lon, 0, 24), 1000, 750, earth, why).empty());
  }
}
