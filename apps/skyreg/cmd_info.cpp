// skyreg info: says what a file is (format, shapes, camera, footprint) or why it is not usable.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <memory>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/dataset/las.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/io/drone_metadata.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/checkpoint.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/io/skyreg_formats.hpp"

namespace skyreg::app {

namespace {
std::string lower_ext(const std::string& path) { return lower_extension(path); }

void print_geodetic(const char* label, const geo::Geodetic& g) {
  std::printf("%s: lat %.7f, lon %.7f, alt %.2f m\n", label, g.lat_deg, g.lon_deg, g.alt_m);
}

void print_footprint(const io::LatLonMap& m) {
  size_t valid = 0;
  double la0 = INFINITY, la1 = -INFINITY, lo0 = INFINITY, lo1 = -INFINITY;
  for (size_t i = 0; i < m.valid.size(); ++i) {
    if (!m.valid.data[i] || !std::isfinite(m.lat.data[i]) || !std::isfinite(m.lon.data[i])) continue;
    ++valid;
    la0 = std::min(la0, m.lat.data[i]);
    la1 = std::max(la1, m.lat.data[i]);
    lo0 = std::min(lo0, m.lon.data[i]);
    lo1 = std::max(lo1, m.lon.data[i]);
  }
  std::printf("valid pixels: %zu of %zu (%.1f%%)\n", valid, m.valid.size(),
              100.0 * double(valid) / double(std::max<size_t>(1, m.valid.size())));
  if (valid)
    std::printf("footprint: lat %.7f .. %.7f, lon %.7f .. %.7f (%.0f m x %.0f m)\n", la0, la1, lo0, lo1,
                (lo1 - lo0) * M_PI / 180 * geo::kSkyRegEarthRadiusM * std::cos((la0 + la1) / 2 * M_PI / 180),
                (la1 - la0) * M_PI / 180 * geo::kSkyRegEarthRadiusM);
}

void print_camera(const camera::PinholeCamera& cam, const geo::EarthModel& earth) {
  std::printf("intrinsics: fx %.3f fy %.3f cx %.3f cy %.3f\n", cam.K(0, 0), cam.K(1, 1), cam.K(0, 2), cam.K(1, 2));
  const std::string problem = cam.problem();
  if (!problem.empty()) {
    std::printf("camera: UNUSABLE: %s\n", problem.c_str());
    return;
  }
  print_geodetic(("camera centre (" + earth.name() + ")").c_str(), earth.to_geodetic(cam.center()));
  const Eigen::Vector3d c = cam.center(), up = c.normalized(), axis = cam.optical_axis_world();
  const double below = std::asin(std::clamp(-axis.dot(up), -1.0, 1.0)) * 180 / M_PI;
  if (below >= 0) std::printf("optical axis: %.1f deg below the horizon\n", below);
  else std::printf("optical axis: %.1f deg ABOVE the horizon (no view of the ground: another rotation convention?)\n", -below);
}

int info_npz(const std::string& path) {
  io::NpzReader z(path);
  const io::NpzKind kind = io::classify_npz(z);
  std::printf("%s: %s\n", path.c_str(), io::npz_kind_name(kind).c_str());
  for (const auto& k : z.keys()) {
    const io::NpyHeader h = z.header(k);
    std::string shape = "(";
    for (size_t i = 0; i < h.shape.size(); ++i) shape += (i ? ", " : "") + std::to_string(h.shape[i]);
    std::printf("  %-20s %-8s %s)\n", k.c_str(), io::dtype_name(h.dtype).c_str(), shape.c_str());
  }
  if (kind == io::NpzKind::Frame) {
    const io::FrameNpz f = io::read_frame_npz(path);
    const geo::EarthModel earth = geo::EarthModel::sphere();
    std::printf("size: %dx%d, vertical FOV %.3f deg\n", f.width(), f.height(), f.fov_vertical_deg);
    print_camera(f.camera(), earth);
    const io::LatLonMap m = io::gps_from_frame(f, earth);
    print_footprint(m);
  } else if (kind == io::NpzKind::Eval) {
    const io::EvalNpz e = io::read_eval_npz(path);
    const geo::EarthModel sphere = geo::EarthModel::sphere(e.wgs84 ? geo::kSkyRegEarthRadiusM : e.mean_earth_radius_m);
    if (e.wgs84) std::printf("size: %dx%d, earth model declared: wgs84\n", e.gps.cols(), e.gps.rows());
    else std::printf("size: %dx%d, mean_earth_radius_m %.1f\n", e.gps.cols(), e.gps.rows(), e.mean_earth_radius_m);
    print_camera(e.camera(), e.earth());
    print_footprint(e.gps);
    if (!e.gps.alt.empty() && e.camera().problem().empty()) {
      std::printf("earth-model check (lat/lon/alt -> ECEF -> pixel, every 4th pixel):\n");
      bool sphere_ok = false, wgs84_ok = false;
      for (const auto& model : {sphere, geo::EarthModel::wgs84()}) {
        const auto c = io::check_reprojection(e.gps, e.camera(), model, 4);
        const bool ok = c.checked > 0 && c.median_px < 5.0 && c.behind * 100 < c.checked;
        (model.is_sphere() ? sphere_ok : wgs84_ok) = ok;
        if (c.behind == c.checked)
          std::printf("  %-8s every point lands behind the camera: INCONSISTENT\n", model.name().c_str());
        else
          std::printf("  %-8s median %.2f px, p95 %.2f px, %zu of %zu behind the camera: %s\n", model.name().c_str(),
                      c.median_px, c.p95_px, c.behind, c.checked, ok ? "consistent" : "INCONSISTENT");
      }
      std::printf("  -> %s\n", sphere_ok   ? "use --earth sphere for this file (WGS84 would misplace every pixel)"
                                : wgs84_ok ? "use --earth wgs84 for this file (the sphere would misplace every pixel)"
                                           : "no Earth model reproduces this file's camera: check the data");
    }
  } else if (kind == io::NpzKind::Prediction) {
    const io::LatLonMap m = io::read_prediction_npz(path);
    std::printf("size: %dx%d\n", m.cols(), m.rows());
    print_footprint(m);
  }
  return 0;
}

// A safetensors file or a PyTorch checkpoint (.pth/.pt): tensors by dtype and the metadata.
int info_checkpoint(const std::string& path) {
  const io::CheckpointReader r(path);
  size_t bytes = 0, params = 0;
  std::map<std::string, size_t> per_dtype;
  for (const auto& k : r.keys()) {
    const auto& t = r.info(k);
    bytes += t.bytes();
    params += io::checked_numel(t.shape, 0);
    per_dtype[io::safetensors_dtype_name(t.dtype)] += 1;
  }
  std::printf("%s: %s, %zu tensors, %zu elements, %.2f MB\n", path.c_str(),
              std::string(r.format()) == "pytorch" ? "PyTorch checkpoint" : "safetensors", r.keys().size(), params,
              double(bytes) / 1e6);
  for (const auto& [d, n] : per_dtype) std::printf("  %s: %zu tensors\n", d.c_str(), n);
  for (const auto& [k, v] : r.metadata())
    std::printf("  metadata %s = %s\n", k.c_str(), v.size() > 120 ? (v.substr(0, 117) + "...").c_str() : v.c_str());
  return 0;
}

// A file's CRS described, or one error naming the file.
geo::CrsDescription describe_crs_of(const std::string& crs, const std::string& path) {
  try {
    return geo::describe_crs(crs);
  } catch (const Error& e) {
    fail(path, e.what());
  }
}

// Lat/lon of a few points of a CRS (corners, centre), for the footprint lines.
void print_extent_latlon(const geo::CrsDescription& crs, const std::vector<std::pair<const char*, cv::Point2d>>& points,
                         const std::string& path) {
  std::unique_ptr<geo::CrsTransform> t;
  try {
    t = std::make_unique<geo::CrsTransform>(crs.horizontal_wkt);
  } catch (const Error& e) {
    fail(path, e.what());
  }
  for (const auto& [name, p] : points) {
    double x = p.x, y = p.y;
    t->forward(1, &x, &y, nullptr);
    if (!std::isfinite(x)) std::printf("  %-12s (PROJ cannot take it to lat/lon)\n", name);
    else std::printf("  %-12s lat %.7f, lon %.7f\n", name, y, x);
  }
}

void print_crs(const geo::CrsDescription& d) {
  std::printf("CRS: %s (%s%s%s)\n", d.name.c_str(), d.geographic ? "geographic, degrees" : "projected, ",
              d.geographic ? "" : d.linear_unit.c_str(), d.bound ? ", with a datum shift to WGS 84" : "");
  if (!d.vertical_unit.empty())
    std::printf("vertical: %s (%s)\n", d.vertical_name.empty() ? "heights" : d.vertical_name.c_str(),
                d.vertical_unit.c_str());
}

int info_las(const std::string& path) {
  const dataset::LasReader r(path);  // header, (E)VLRs and CRS; the point count is checked against the size
  const dataset::LasHeader& h = r.header();
  std::printf("%s: %s %d.%d, point format %d (%d-byte records), %llu points\n", path.c_str(),
              h.compressed ? "LAZ (compressed LAS)" : "LAS", h.version_major, h.version_minor, h.point_format,
              h.record_length, static_cast<unsigned long long>(h.point_count));
  if (h.compressed) std::printf("compression: %s\n", h.compression.c_str());
  if (!h.compatibility.empty()) std::printf("stored in %s\n", h.compatibility.c_str());
  // A CRS without an EPSG code by its name, not its whole WKT (43 lines for a compound WKT2).
  std::string shown = r.crs().horizontal.empty() ? "none usable" : r.crs().horizontal;
  std::optional<geo::CrsDescription> d;
  if (!r.crs().horizontal.empty()) {
    try {
      d = geo::describe_crs(r.crs().horizontal);
    } catch (const Error&) {
    }
    if (r.crs().horizontal.rfind("EPSG:", 0) != 0 && d) shown = "'" + d->name + "' (no EPSG code)";
  }
  const std::string source = r.crs().source.empty() ? "the file has no projection records" : "from " + r.crs().source;
  std::printf("CRS: %s (%s)%s\n", shown.c_str(), source.c_str(),
              r.crs().vertical_epsg ? (", vertical EPSG:" + std::to_string(r.crs().vertical_epsg)).c_str() : "");
  const int digits = d && d->geographic ? 7 : 3;  // degrees to a centimetre, like metres and feet
  std::printf("bounds: x %.*f .. %.*f, y %.*f .. %.*f, z %.3f .. %.3f\n", digits, h.min.x(), digits, h.max.x(), digits,
              h.min.y(), digits, h.max.y(), h.min.z(), h.max.z());
  if (r.crs().horizontal.empty()) {
    std::printf("extent in lat/lon: unknown (no usable CRS%s)\n",
                r.crs().note.empty() ? "" : (": " + r.crs().note).c_str());
    return 0;
  }
  std::printf("extent in lat/lon (WGS 84, through PROJ):\n");
  print_extent_latlon(describe_crs_of(r.crs().horizontal, path),
                      {{"south-west", {h.min.x(), h.min.y()}},
                       {"north-east", {h.max.x(), h.max.y()}},
                       {"centre", {(h.min.x() + h.max.x()) / 2, (h.min.y() + h.max.y()) / 2}}},
                      path);
  std::printf("heights: z in %s%s\n",
              r.crs().vertical_unit_m == 1 ? "metres" : (std::to_string(r.crs().vertical_unit_m) + " m units").c_str(),
              r.crs().vertical_unit_assumed ? " (assumed: the file states no vertical unit)" : "");
  return 0;
}

// EXIF/XMP of a drone photo (exiv2), for `info IMAGE`.
void print_drone_metadata(const std::string& path, int width, int height) {
  const io::DroneMetadata m = io::read_drone_metadata(path);
  if (m.empty()) {
    std::printf("metadata: none (no EXIF GPS, camera or drone XMP)\n");
    return;
  }
  if (!m.make.empty() || !m.model.empty()) std::printf("camera: %s %s\n", m.make.c_str(), m.model.c_str());
  if (m.lat_deg) std::printf("GPS: lat %.7f, lon %.7f (%s)\n", *m.lat_deg, *m.lon_deg, m.position_from.c_str());
  if (m.gps_alt_m)
    std::printf("GPS altitude: %.2f m (EXIF, %s sea level)\n", *m.gps_alt_m, *m.gps_alt_m < 0 ? "below" : "above");
  if (m.absolute_alt_m) std::printf("absolute altitude: %.2f m (XMP)\n", *m.absolute_alt_m);
  if (m.relative_alt_m) std::printf("relative altitude: %.2f m above take-off (XMP)\n", *m.relative_alt_m);
  const auto angle = [](const std::optional<double>& a) {
    char b[32];
    if (!a) return std::string("-");
    std::snprintf(b, sizeof b, "%.2f", *a);
    return std::string(b);
  };
  std::string gimbal_from = m.orientation_from;  // the heading's source, less which of the maker's yaws it is
  if (const size_t k = gimbal_from.find(" ("); k != std::string::npos && gimbal_from.rfind("XMP drone-dji", 0) == 0)
    gimbal_from.resize(k);
  if (m.gimbal_yaw_deg || m.gimbal_pitch_deg || m.gimbal_roll_deg)
    std::printf("gimbal: yaw %s, pitch %s, roll %s deg (%s)\n", angle(m.gimbal_yaw_deg).c_str(),
                angle(m.gimbal_pitch_deg).c_str(), angle(m.gimbal_roll_deg).c_str(), gimbal_from.c_str());
  if (m.flight_yaw_deg || m.flight_pitch_deg || m.flight_roll_deg)
    std::printf("aircraft: yaw %s, pitch %s, roll %s deg\n", angle(m.flight_yaw_deg).c_str(),
                angle(m.flight_pitch_deg).c_str(), angle(m.flight_roll_deg).c_str());
  if (m.focal_mm) std::printf("focal length: %.2f mm\n", *m.focal_mm);
  if (m.focal_35mm) std::printf("35 mm equivalent: %.0f mm\n", *m.focal_35mm);
  if (m.calibrated_focal_px) std::printf("calibrated focal: %.2f px (XMP)\n", *m.calibrated_focal_px);
  std::string how;
  if (const auto f = m.focal_px(width, height, &how))
    std::printf("focal in pixels: %.1f (from the %s; --focal exif)\n", *f, how.c_str());
  if (m.gps_img_direction_deg) std::printf("image direction: %.2f deg (EXIF GPSImgDirection)\n", *m.gps_img_direction_deg);
  if (m.exif_width > 0)
    std::printf("EXIF size: %dx%d%s\n", m.exif_width, m.exif_height,
                m.turned_against_exif_size(width, height) ? " (the pixels are turned against it: rotated after the shot)"
                                                          : "");
  if (m.orientation != 1)
    std::printf("EXIF orientation: %d (viewers turn it; skyreg registers the pixels as stored)\n", m.orientation);
  for (const std::string& p : m.problems) std::printf("unusable: %s\n", p.c_str());
}

// The file's bands as stored: read_georaster adds a mask of the file's own as a band, and reads
// colour-table indices as four colour bands.
std::string stored_bands(const io::GeoRaster& g) {
  if (g.palette) return std::string("1 band of colour-table indices") + (g.mask_band ? " and a mask (no data where 0)" : "");
  return std::to_string(g.band_names.size() - (g.mask_band ? 1 : 0)) + " band(s)" +
         (g.mask_band ? " and a mask (no data where 0)" : "");
}

int info_image(const std::string& path, const io::GeoRaster& header) {
  std::printf("%s: image %dx%d, %s%s\n", path.c_str(), header.width, header.height, stored_bands(header).c_str(),
              header.driver.empty() ? "" : (", " + header.driver).c_str());
  print_drone_metadata(path, header.width, header.height);
  return 0;
}

int info_raster(const std::string& path) {
  const io::GeoRaster g = io::read_georaster(path, /*read_pixels=*/false);  // a county mosaic is not read whole
  const bool georeferenced = g.has_geotransform && !g.crs_wkt.empty();
  const std::string ext = lower_ext(path);
  if (!georeferenced && (ext == ".tif" || ext == ".tiff")) {  // a drone TIFF, say
    std::printf("georeferencing: none (%s)\n", g.has_geotransform ? "no CRS" : "no geotransform");
    return info_image(path, g);
  }
  std::printf("%s: raster %dx%d, %s%s\n", path.c_str(), g.width, g.height, stored_bands(g).c_str(),
              g.driver.empty() ? "" : (", " + g.driver).c_str());
  if (g.block_width > 0)
    std::printf("blocks: %dx%d, %d overview level(s)%s%s\n", g.block_width, g.block_height, g.overviews,
                g.nodata ? (", nodata " + std::to_string(*g.nodata)).c_str() : "",
                g.unit.empty() ? "" : (", unit " + g.unit).c_str());
  const int colours = int(g.band_names.size()) - (g.alpha_band ? 1 : 0);
  if (g.rgb_from == "band names" || (g.rgb_from == "first three" && colours > 3))
    std::printf("colour: bands %d, %d, %d as red, green, blue (%s)\n", g.rgb_bands[0] + 1, g.rgb_bands[1] + 1,
                g.rgb_bands[2] + 1, g.rgb_from == "band names" ? "by their names" : "the first three: nothing says which");
  if (!georeferenced) {
    std::printf("georeferencing: none (%s)\n", g.has_geotransform ? "no CRS" : "no geotransform");
    return 0;
  }
  const geo::CrsDescription d = describe_crs_of(g.crs_wkt, path);
  print_crs(d);
  const auto& gt = g.geotransform;
  if (gt[2] == 0 && gt[4] == 0)
    std::printf("pixel size: %.6g x %.6g (%s)\n", gt[1], gt[5], d.geographic ? "degrees" : d.linear_unit.c_str());
  else  // a rotated grid: the lengths of a pixel's sides, and the turn of its rows from east
    std::printf("pixel size: %.6g x %.6g (%s), rows turned %.2f degrees from east (counter-clockwise)\n",
                std::hypot(gt[1], gt[4]), std::hypot(gt[2], gt[5]), d.geographic ? "degrees" : d.linear_unit.c_str(),
                std::atan2(gt[4], gt[1]) * 180 / M_PI);
  if (gt[1] * gt[5] - gt[2] * gt[4] > 0)
    std::printf("grid: a mirror image of the ground (south-up or east to west); register reads it mirrored back\n");
  std::printf("corners and centre in lat/lon (WGS 84, through PROJ):\n");
  const auto at = [&](double u, double v) { return g.pixel_center_to_crs(u, v); };
  print_extent_latlon(d,
                      {{"top-left", at(-0.5, -0.5)},
                       {"top-right", at(g.width - 0.5, -0.5)},
                       {"bottom-right", at(g.width - 0.5, g.height - 0.5)},
                       {"bottom-left", at(-0.5, g.height - 0.5)},
                       {"centre", at((g.width - 1) / 2.0, (g.height - 1) / 2.0)}},
                      path);
  return 0;
}

int run_info(const std::string& path) {
  if (!path_exists(path)) fail(path, "no such file");
  if (path_is_directory(path)) fail(path, "is a folder; give a file");
  const std::string ext = lower_ext(path);
  if (ext == ".npz") return info_npz(path);
  if (ext == ".npy") {
    const io::NdArray a = io::read_npy(path);
    std::printf("%s: .npy array, %s %s\n", path.c_str(), io::dtype_name(a.dtype).c_str(), a.shape_string().c_str());
    return 0;
  }
  if (ext == ".safetensors" || ext == ".pth" || ext == ".pt") return info_checkpoint(path);
  if (ext == ".las" || ext == ".laz") return info_las(path);
  if (ext == ".json") {
    const auto j = io::read_json(path);
    if (j.is_object() && j.value("tool", "") == "skyreg eval" && j.contains("per_image") && j.at("per_image").is_array()) {
      std::printf("%s: skyreg eval results, %zu images\n", path.c_str(), j.at("per_image").size());
      return 0;
    }
    std::printf("%s: JSON document\n", path.c_str());
    return 0;
  }
  if (ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".jpe" || ext == ".jfif") {
    io::GeoRaster header;
    try {
      header = io::read_georaster(path, /*read_pixels=*/false);
    } catch (const Error&) {
      fail(path, "not a readable image (corrupt or unsupported format)");
    }
    return info_image(path, header);
  }
  return info_raster(path);  // GeoTIFF and every other format GDAL opens
}
}  // namespace

void add_info_command(CLI::App& app, Runner& run) {
  auto path = std::make_shared<std::string>();
  CLI::App* s = app.add_subcommand("info", "Say what a file is (format, shapes, camera, footprint) or why not");
  s->add_option("file", *path, "NPZ, NPY, safetensors, PyTorch .pth, GeoTIFF, LAS/LAZ, image or JSON file")->required();
  s->callback([path, &run] { run = [path] { return run_info(*path); }; });
}

}  // namespace skyreg::app
