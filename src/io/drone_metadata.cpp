// exiv2 (Debian's libexiv2) reads the EXIF and XMP: both are nested binary/XML formats with
// maker-specific quirks that a well-kept library already handles.
#include "skyreg/io/drone_metadata.hpp"

#include <exiv2/exiv2.hpp>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <set>
#include <utility>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

namespace {
void init_exiv2() {
  static std::once_flag once;
  std::call_once(once, [] {
    Exiv2::XmpParser::initialize();           // before any use from several threads
    Exiv2::LogMsg::setLevel(Exiv2::LogMsg::mute);  // problems reach users as one skyreg error, not exiv2's log
  });
}

// A number written as XMP text ("+100.20", "-12.5"); nullopt if it is not one.
std::optional<double> number(const std::string& text) {
  const char* s = text.c_str();
  char* end = nullptr;
  const double x = std::strtod(s, &end);
  if (end == s || !std::isfinite(x)) return std::nullopt;
  while (*end == ' ') ++end;
  if (*end != '\0') return std::nullopt;
  return x;
}

// An EXIF rational as a number. Unsigned ones (GPS, focal lengths) are read as unsigned: exiv2
// 0.27's toRational() makes them signed, so a numerator over 2^31 (3372340000/200000000 seconds, a
// valid way to write them) turned negative.
std::pair<double, double> rational_parts(const Exiv2::Exifdatum& d, long i) {
  if (const auto* u = dynamic_cast<const Exiv2::URationalValue*>(&d.value())) {
    const Exiv2::URational r = u->value_.at(size_t(i));
    return {double(r.first), double(r.second)};
  }
  const Exiv2::Rational r = d.toRational(i);
  return {double(r.first), double(r.second)};
}

std::optional<double> rational(const Exiv2::Exifdatum& d, long i = 0) {
  if (d.count() <= i) return std::nullopt;
  const auto [num, den] = rational_parts(d, i);
  if (den == 0) return std::nullopt;
  return num / den;
}

// 0/0, which some writers put in a GPS field they leave unused (the seconds of decimal minutes).
bool zero_over_zero(const Exiv2::Exifdatum& d, long i) {
  return d.count() > i && rational_parts(d, i) == std::pair<double, double>(0, 0);
}

// EXIF GPS degrees, minutes, seconds with its N/S or E/W reference.
// Throws skyreg::Error (without the file's name) for a malformed one.
double gps_angle(const Exiv2::ExifData& exif, const char* key, const char* ref_key, const char* negative,
                 double limit) {
  const auto d = exif.findKey(Exiv2::ExifKey(key));
  const auto bad = [&](const std::string& why) { fail(std::string("malformed EXIF ") + key + ": " + why); };
  if (d->count() != 3) bad("expected degrees, minutes, seconds, got " + std::to_string(d->count()) + " values");
  const auto deg = rational(*d, 0);
  const auto min = zero_over_zero(*d, 1) ? std::optional<double>(0) : rational(*d, 1);
  const auto sec = zero_over_zero(*d, 2) ? std::optional<double>(0) : rational(*d, 2);
  if (!deg || !min || !sec) bad("a value with a zero denominator");
  // 60 (a rounded 59.9999) is taken as the next minute or degree; more is no angle.
  if (*deg < 0 || *min < 0 || *min > 60 || *sec < 0 || *sec > 60) bad("minutes or seconds out of range");
  double a = *deg + *min / 60 + *sec / 3600;
  const auto r = exif.findKey(Exiv2::ExifKey(ref_key));
  if (r == exif.end()) bad(std::string("no ") + ref_key);
  const std::string ref = r->toString();
  const char first = ref.empty() ? '\0' : char(std::toupper(static_cast<unsigned char>(ref[0])));
  if (first != negative[0] && first != (negative[0] == 'S' ? 'N' : 'E')) bad(std::string(ref_key) + " is '" + ref + "'");
  if (first == negative[0]) a = -a;
  if (std::abs(a) > limit) bad("outside +-" + std::to_string(int(limit)) + " degrees");
  return a;
}
}  // namespace

bool DroneMetadata::empty() const {
  return make.empty() && model.empty() && !lat_deg && !gps_alt_m && !absolute_alt_m && !relative_alt_m &&
         !gimbal_yaw_deg && !flight_yaw_deg && !focal_mm && !focal_35mm && !calibrated_focal_px &&
         !gps_img_direction_deg && problems.empty() && orientation == 1;
}

std::optional<double> DroneMetadata::heading_deg() const {
  if (gimbal_yaw_deg) return gimbal_yaw_deg;
  if (flight_yaw_deg) return flight_yaw_deg;
  return gps_img_direction_deg;
}

bool DroneMetadata::turned_against_exif_size(int width, int height) const {
  return exif_width > 0 && exif_height > 0 && exif_width != exif_height && width != height &&
         (exif_width > exif_height) != (width > height);
}

bool DroneMetadata::rolled_on_side() const { return gimbal_roll_deg && std::abs(*gimbal_roll_deg) > 45; }

std::string DroneMetadata::problems_text() const {
  std::string t;
  for (const std::string& p : problems) t += "; " + p;
  return t;
}

std::optional<double> DroneMetadata::focal_px(int width, int height, std::string* how) const {
  const auto say = [&](const std::string& s) {
    if (how) *how = s;
  };
  const std::optional<double> from_35mm =
      focal_35mm && *focal_35mm > 0
          ? std::optional<double>(*focal_35mm * std::hypot(double(width), double(height)) / std::hypot(36.0, 24.0))
          : std::nullopt;
  // The camera's full image: to this image by the EXIF size. A copy turned a quarter (portrait of a
  // landscape photo) compares its long side with the EXIF long side. The 35 mm equivalent, which does
  // not depend on the size, checks the result: a copy resized without an EXIF size, or with one its
  // exporter updated, gives a focal off by the resize factor.
  const auto to_this_image = [&](double px, const char* source) -> std::optional<double> {
    std::string note = source;
    double here = px;
    if (exif_width > 0) {
      const bool turned = turned_against_exif_size(width, height);
      if (turned) note += ", scaled by the long sides (the pixels are turned against the EXIF size)";
      here = px * (turned ? double(std::max(width, height)) / std::max(exif_width, exif_height) : double(width) / exif_width);
    }
    if (from_35mm && std::abs(std::log(here / *from_35mm)) > std::log(1.15)) {
      char b[300];
      std::snprintf(b, sizeof b, "35 mm equivalent focal length over the frame diagonal (EXIF); the %s gives %.0f px%s: "
                    "the photo was resized or cropped?", source, here,
                    exif_width > 0 ? " by the EXIF size" : ", for the camera's full size");
      say(b);
      return from_35mm;
    }
    say(note);
    return here;
  };
  if (calibrated_focal_px && *calibrated_focal_px > 0)
    return to_this_image(*calibrated_focal_px, "calibrated focal length (XMP)");
  if (focal_mm && *focal_mm > 0 && focal_plane_px_per_mm && *focal_plane_px_per_mm > 0)
    return to_this_image(*focal_mm * *focal_plane_px_per_mm, "FocalLength x FocalPlaneXResolution (EXIF)");
  if (from_35mm) {
    say("35 mm equivalent focal length over the frame diagonal (EXIF)");
    return from_35mm;
  }
  return std::nullopt;
}

DroneMetadata read_drone_metadata(const std::string& path) {
  if (!path_exists(path)) fail(path, "no such file");
  init_exiv2();
  DroneMetadata m;
  try {
    auto image = Exiv2::ImageFactory::open(path);
    if (!image.get()) fail(path, "exiv2 cannot open it");
    image->readMetadata();
    // The EXIF, with what XMP's exif: and tiff: properties add where the EXIF itself has nothing (a
    // Lightroom or Photoshop export, a PNG with XMP only: exif:GPSLatitude "47,36.281028N"), through
    // exiv2's own XMP to EXIF conversion.
    Exiv2::ExifData exif = image->exifData();
    std::set<std::string> from_xmp;
    if (!image->xmpData().empty()) {
      Exiv2::ExifData converted;
      try {
        Exiv2::copyXmpToExif(image->xmpData(), converted);
      } catch (const std::exception&) {
        converted.clear();  // XMP that does not convert adds nothing
      }
      // The GPS tags as a whole, and only when the EXIF has no position: a latitude of one and a
      // longitude of the other would be no one's position.
      const bool exif_has_position = exif.findKey(Exiv2::ExifKey("Exif.GPSInfo.GPSLatitude")) != exif.end() ||
                                     exif.findKey(Exiv2::ExifKey("Exif.GPSInfo.GPSLongitude")) != exif.end();
      for (const auto& d : converted) {
        if (d.groupName() == "GPSInfo" && exif_has_position) continue;
        if (exif.findKey(Exiv2::ExifKey(d.key())) == exif.end()) {
          exif.add(d);
          from_xmp.insert(d.key());
        }
      }
    }
    const auto text = [&](const char* key) {
      const auto d = exif.findKey(Exiv2::ExifKey(key));
      return d == exif.end() ? std::string() : d->toString();
    };
    const auto exif_number = [&](const char* key) -> std::optional<double> {
      const auto d = exif.findKey(Exiv2::ExifKey(key));
      if (d == exif.end() || d->count() < 1) return std::nullopt;
      if (d->typeId() == Exiv2::unsignedRational || d->typeId() == Exiv2::signedRational) return rational(*d);
      const double x = d->toFloat(0);
      return std::isfinite(x) ? std::optional<double>(x) : std::nullopt;
    };
    m.make = text("Exif.Image.Make");
    m.model = text("Exif.Image.Model");
    const bool has_lat = exif.findKey(Exiv2::ExifKey("Exif.GPSInfo.GPSLatitude")) != exif.end();
    const bool has_lon = exif.findKey(Exiv2::ExifKey("Exif.GPSInfo.GPSLongitude")) != exif.end();
    const std::string status = text("Exif.GPSInfo.GPSStatus");
    const bool no_fix = !status.empty() && (status[0] == 'V' || status[0] == 'v');
    const std::string gps_source = from_xmp.count("Exif.GPSInfo.GPSLatitude") ? "XMP exif:GPS" : "EXIF GPS";
    if (has_lat != has_lon) {
      m.problems.push_back("malformed " + gps_source + ": a latitude without a longitude or the reverse");
    } else if (has_lat && no_fix) {
      // The maker's XMP position (below), from its own record of the flight, stands; info shows which.
      m.problems.push_back("EXIF GPSStatus is V: the receiver had no fix (its EXIF position is not used)");
    } else if (has_lat) {
      try {
        const double lat = gps_angle(exif, "Exif.GPSInfo.GPSLatitude", "Exif.GPSInfo.GPSLatitudeRef", "S", 90);
        const double lon = gps_angle(exif, "Exif.GPSInfo.GPSLongitude", "Exif.GPSInfo.GPSLongitudeRef", "W", 180);
        if (lat == 0 && lon == 0) {
          m.problems.push_back(gps_source + " is 0, 0: what cameras write before the receiver has a fix (not used)");
        } else {
          m.lat_deg = lat;
          m.lon_deg = lon;
          m.position_from = gps_source;
        }
      } catch (const Error& e) {
        std::string why = e.what();
        if (gps_source != "EXIF GPS" && why.rfind("malformed EXIF ", 0) == 0) why.replace(0, 15, "malformed (from XMP) EXIF ");
        m.problems.push_back(why);
      }
    }
    if (const auto o = exif_number("Exif.Image.Orientation"); o && *o >= 1 && *o <= 8) m.orientation = int(*o);
    if (const auto dir = exif_number("Exif.GPSInfo.GPSImgDirection"); dir && *dir >= 0 && *dir <= 360) {
      const std::string ref = text("Exif.GPSInfo.GPSImgDirectionRef");
      if (ref.empty() || ref[0] == 'T' || ref[0] == 't')
        m.gps_img_direction_deg = *dir;
      else  // magnetic north is 10-20 degrees off true north in places
        m.problems.push_back("EXIF GPSImgDirection is magnetic (GPSImgDirectionRef " + ref + "), not true north");
    }
    if (const auto a = exif_number("Exif.GPSInfo.GPSAltitude")) {
      const auto ref = exif.findKey(Exiv2::ExifKey("Exif.GPSInfo.GPSAltitudeRef"));
      m.gps_alt_m = (ref != exif.end() && ref->count() > 0 && ref->toLong(0) == 1) ? -*a : *a;
    }
    m.focal_mm = exif_number("Exif.Photo.FocalLength");
    m.focal_35mm = exif_number("Exif.Photo.FocalLengthIn35mmFilm");
    if (const auto res = exif_number("Exif.Photo.FocalPlaneXResolution")) {
      const auto unit = exif_number("Exif.Photo.FocalPlaneResolutionUnit");
      const double per = !unit || *unit == 2 ? 25.4 : *unit == 3 ? 10.0 : *unit == 4 ? 1.0 : 0.0;
      if (per > 0 && *res > 0) m.focal_plane_px_per_mm = *res / per;
    }
    if (const auto w = exif_number("Exif.Photo.PixelXDimension")) m.exif_width = int(*w);
    if (const auto h = exif_number("Exif.Photo.PixelYDimension")) m.exif_height = int(*h);

    // XMP of the drone makers: by namespace prefix and property name, whatever the URI's spelling.
    const Exiv2::XmpData& xmp = image->xmpData();
    const auto xmp_number = [&](const char* prefix, std::initializer_list<const char*> names) -> std::optional<double> {
      for (const auto& d : xmp) {
        if (d.groupName() != prefix) continue;
        for (const char* n : names)
          if (d.tagName() == n) {
            const auto x = number(d.toString());
            if (!x) m.problems.push_back(std::string("malformed XMP ") + prefix + ":" + n + ": '" + d.toString() + "'");
            return x;
          }
      }
      return std::nullopt;
    };
    const auto xmp_text = [&](const char* prefix, const char* name) {
      for (const auto& d : xmp)
        if (d.groupName() == prefix && d.tagName() == name) return d.toString();
      return std::string();
    };
    // A maker's XMP position, where EXIF has none: used when it is one, said when it is not.
    const auto take_xmp_position = [&](const char* ns, const std::optional<double>& lat, const std::optional<double>& lon) {
      if (m.lat_deg || !lat || !lon) return;
      if (std::abs(*lat) > 90 || std::abs(*lon) > 180)
        m.problems.push_back(std::string("malformed XMP ") + ns + " GPS: out of range");
      else if (*lat == 0 && *lon == 0)
        m.problems.push_back(std::string("XMP ") + ns + " GPS is 0, 0: what cameras write before the receiver has a fix (not used)");
      else {
        m.lat_deg = lat;
        m.lon_deg = lon;
        m.position_from = std::string("XMP ") + ns;
      }
    };
    take_xmp_position("drone-dji", xmp_number("drone-dji", {"GpsLatitude", "Latitude"}),
                      xmp_number("drone-dji", {"GpsLongitude", "GpsLongtitude", "Longitude"}));  // DJI's own typo
    m.absolute_alt_m = xmp_number("drone-dji", {"AbsoluteAltitude"});
    m.relative_alt_m = xmp_number("drone-dji", {"RelativeAltitude"});
    m.calibrated_focal_px = xmp_number("drone-dji", {"CalibratedFocalLength"});
    m.gimbal_yaw_deg = xmp_number("drone-dji", {"GimbalYawDegree"});
    m.gimbal_pitch_deg = xmp_number("drone-dji", {"GimbalPitchDegree"});
    m.gimbal_roll_deg = xmp_number("drone-dji", {"GimbalRollDegree"});
    m.flight_yaw_deg = xmp_number("drone-dji", {"FlightYawDegree"});
    m.flight_pitch_deg = xmp_number("drone-dji", {"FlightPitchDegree"});
    m.flight_roll_deg = xmp_number("drone-dji", {"FlightRollDegree"});
    if (m.gimbal_yaw_deg) m.orientation_from = "XMP drone-dji (gimbal)";
    else if (m.flight_yaw_deg) m.orientation_from = "XMP drone-dji (aircraft)";
    if (!m.gimbal_yaw_deg) {
      if (const auto yaw = xmp_number("drone-parrot", {"CameraYawDegree"})) {  // else DJI's pitch and roll stay
        m.gimbal_yaw_deg = yaw;
        m.gimbal_pitch_deg = xmp_number("drone-parrot", {"CameraPitchDegree"});
        m.gimbal_roll_deg = xmp_number("drone-parrot", {"CameraRollDegree"});
        m.orientation_from = "XMP drone-parrot";
      }
    }
    // Skydio's drone-skydio: its position, and the camera's orientation (yaw clockwise from north,
    // as DJI's) in a CameraOrientationNED structure.
    take_xmp_position("drone-skydio", xmp_number("drone-skydio", {"Latitude"}), xmp_number("drone-skydio", {"Longitude"}));
    if (!m.absolute_alt_m) m.absolute_alt_m = xmp_number("drone-skydio", {"AbsoluteAltitude"});
    if (!m.relative_alt_m) m.relative_alt_m = xmp_number("drone-skydio", {"RelativeAltitude"});
    if (!m.gimbal_yaw_deg && !m.flight_yaw_deg) {
      if (const auto yaw = xmp_number("drone-skydio", {"CameraOrientationNED/drone-skydio:Yaw"})) {
        m.gimbal_yaw_deg = yaw;
        m.gimbal_pitch_deg = xmp_number("drone-skydio", {"CameraOrientationNED/drone-skydio:Pitch"});
        m.gimbal_roll_deg = xmp_number("drone-skydio", {"CameraOrientationNED/drone-skydio:Roll"});
        m.orientation_from = "XMP drone-skydio";
      }
    }
    if (!m.gimbal_yaw_deg && !m.flight_yaw_deg) {
      m.gimbal_yaw_deg = xmp_number("Camera", {"Yaw"});  // Pix4D's camera namespace (senseFly, Sequoia)
      if (m.gimbal_yaw_deg) m.orientation_from = "XMP Camera (Pix4D)";
    }
    if (!m.gimbal_yaw_deg && !m.flight_yaw_deg && m.gps_img_direction_deg) m.orientation_from = "EXIF GPSImgDirection";
    if (m.make.empty()) m.make = xmp_text("tiff", "Make");
    if (m.model.empty()) m.model = xmp_text("tiff", "Model");
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    fail(path, std::string("cannot read its metadata (corrupt EXIF/XMP?): ") + e.what());
  }
  return m;
}

}  // namespace skyreg::io
