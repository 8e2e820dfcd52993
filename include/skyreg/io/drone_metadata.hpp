#pragma once
// What a drone photo says about itself: EXIF (GPS, focal length, camera) and the XMP that drone
// makers add (DJI's drone-dji, Parrot's drone-parrot, Pix4D's Camera namespace), read with exiv2.
#include <optional>
#include <string>

namespace skyreg::io {

struct DroneMetadata {
  std::string make, model;
  // Position: EXIF GPS, or the maker's XMP where EXIF has none. Degrees (north, east positive).
  std::optional<double> lat_deg, lon_deg;
  std::optional<double> gps_alt_m;       // EXIF GPSAltitude (above sea level, negative below)
  std::optional<double> absolute_alt_m;  // the maker's absolute altitude (DJI AbsoluteAltitude)
  std::optional<double> relative_alt_m;  // above the take-off point (DJI RelativeAltitude)
  std::string position_from;             // "EXIF GPS", "XMP drone-dji", ...
  // Camera orientation, degrees: yaw clockwise from north, pitch (-90 looks straight down), roll.
  std::optional<double> gimbal_yaw_deg, gimbal_pitch_deg, gimbal_roll_deg;
  std::optional<double> flight_yaw_deg, flight_pitch_deg, flight_roll_deg;  // the aircraft's
  std::string orientation_from;
  std::optional<double> focal_mm;               // EXIF FocalLength
  std::optional<double> focal_35mm;             // EXIF FocalLengthIn35mmFilm
  std::optional<double> focal_plane_px_per_mm;  // EXIF FocalPlaneXResolution in pixels per mm
  std::optional<double> calibrated_focal_px;    // DJI CalibratedFocalLength (pixels)
  int exif_width = 0, exif_height = 0;          // EXIF PixelX/YDimension (0: absent)

  bool empty() const;
  // The camera's heading for a heading prior: gimbal yaw, else the aircraft's yaw.
  std::optional<double> heading_deg() const;
  // Focal length in pixels of an image `width` x `height` (the file's own size): the maker's
  // calibrated focal, else FocalLength x FocalPlaneXResolution, else the 35 mm equivalent over the
  // 35 mm frame's diagonal (43.27 mm); `how` says which. nullopt without any of them.
  std::optional<double> focal_px(int width, int height, std::string* how = nullptr) const;
};

// Reads a JPEG, PNG or TIFF's metadata. An image without any gives an empty DroneMetadata; a file
// exiv2 cannot parse (corrupt EXIF, truncated segments) or whose GPS tags are malformed throws
// skyreg::Error naming the file.
DroneMetadata read_drone_metadata(const std::string& path);

}  // namespace skyreg::io
