#pragma once
// What a drone photo says about itself: EXIF (GPS, focal length, camera) and the XMP that drone
// makers add (DJI's drone-dji, Parrot's drone-parrot, Pix4D's Camera namespace), read with exiv2.
#include <optional>
#include <string>
#include <vector>

namespace skyreg::io {

struct DroneMetadata {
  std::string make, model;
  // Position: EXIF GPS, or the maker's XMP where EXIF has none. Degrees (north, east positive).
  std::optional<double> lat_deg, lon_deg;
  std::optional<double> gps_alt_m;       // EXIF GPSAltitude (above sea level, negative below)
  std::optional<double> absolute_alt_m;  // the maker's absolute altitude (DJI AbsoluteAltitude)
  std::optional<double> relative_alt_m;  // above the take-off point (DJI RelativeAltitude)
  std::string position_from;             // "EXIF GPS", "XMP exif:GPS", "XMP drone-dji", ...
  // Camera orientation, degrees: yaw clockwise from north, pitch (-90 looks straight down), roll.
  std::optional<double> gimbal_yaw_deg, gimbal_pitch_deg, gimbal_roll_deg;
  std::optional<double> flight_yaw_deg, flight_pitch_deg, flight_roll_deg;  // the aircraft's
  std::string orientation_from;           // where the yaw came from
  std::optional<double> gps_img_direction_deg;  // EXIF GPSImgDirection (the camera's heading)
  std::optional<double> focal_mm;               // EXIF FocalLength
  std::optional<double> focal_35mm;             // EXIF FocalLengthIn35mmFilm
  std::optional<double> focal_plane_px_per_mm;  // EXIF FocalPlaneXResolution in pixels per mm
  std::optional<double> calibrated_focal_px;    // DJI CalibratedFocalLength (pixels)
  int exif_width = 0, exif_height = 0;          // EXIF PixelX/YDimension (0: absent)
  // EXIF Orientation (1-8; 1 when absent): how viewers turn the stored pixels. skyreg registers the
  // pixels as stored, the frame the camera's EXIF/XMP describe.
  int orientation = 1;
  // Tags that are there but unusable (malformed GPS, a void fix, malformed XMP numbers), each as
  // "what: why"; the values they would give stay empty, and whoever needs one says why it is missing.
  std::vector<std::string> problems;

  bool empty() const;
  // The camera's heading for a heading prior: gimbal yaw, else the aircraft's yaw, else EXIF
  // GPSImgDirection.
  std::optional<double> heading_deg() const;
  // Focal length in pixels of an image `width` x `height` (the file's own size): the maker's
  // calibrated focal, else FocalLength x FocalPlaneXResolution, else the 35 mm equivalent over the
  // 35 mm frame's diagonal (43.27 mm); `how` says which. The first two are for the camera's full
  // image: scaled to this one by the EXIF size (by the long sides, for pixels turned against it);
  // a 35 mm equivalent that disagrees by over 15% (a copy resized without an EXIF size, or with one
  // its exporter updated) is used instead. nullopt without any of them.
  std::optional<double> focal_px(int width, int height, std::string* how = nullptr) const;
  // The pixels are turned a quarter against the EXIF size (a portrait copy of a landscape photo,
  // rotated after it was taken): the camera's yaw is then not the heading of these pixels.
  bool turned_against_exif_size(int width, int height) const;
  // The gimbal is rolled on its side (over 45 deg: turned for portrait photos), so its yaw is not the
  // heading of the image's top.
  bool rolled_on_side() const;
  // "; " + the problems, or "" when there are none: for an error that says a value is missing.
  std::string problems_text() const;
};

// Reads a JPEG, PNG or TIFF's metadata. An image without any gives an empty DroneMetadata; a file
// exiv2 cannot parse (corrupt EXIF, truncated segments) throws skyreg::Error naming the file. A
// malformed tag does not hide the others: it goes to `problems`.
DroneMetadata read_drone_metadata(const std::string& path);

}  // namespace skyreg::io
