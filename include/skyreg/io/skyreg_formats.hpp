#pragma once
// The SkyReg file formats (DESIGN.md): frame NPZ (depth + vertical FOV + ECEF pose), eval NPZ
// (per-pixel lat/lon/alt + K + cam2world) and prediction NPZ (the layouts the evaluator accepts).
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/core/raster.hpp"
#include "skyreg/geo/earth_model.hpp"
#include "skyreg/io/npz.hpp"

namespace skyreg::io {

enum class NpzKind { Frame, Eval, Prediction, Unknown };
std::string npz_kind_name(NpzKind k);
NpzKind classify_npz(const NpzReader& npz);

// Per-pixel geodetic map: the prediction format and the ground truth the evaluator compares.
struct LatLonMap {
  Raster<double> lat, lon;
  Raster<uint8_t> valid;
  Raster<double> alt;  // empty when unknown
  // A map of the given size with every pixel unknown (NaN lat/lon/alt, invalid).
  static LatLonMap unknown(int cols, int rows) {
    LatLonMap m;
    m.lat = Raster<double>(rows, cols, std::numeric_limits<double>::quiet_NaN());
    m.lon = m.lat;
    m.alt = m.lat;
    m.valid = Raster<uint8_t>(rows, cols, 0);
    return m;
  }
  int rows() const { return lat.rows; }
  int cols() const { return lat.cols; }
};

struct FrameNpz {  // Landmark/Suburban GT_NPZ and GT_Sat_NPZ
  Raster<double> depth;  // metres along the optical axis; invalid where not finite or <= 0
  double fov_vertical_deg = 0;
  Eigen::Vector3d pos_ecef = Eigen::Vector3d::Zero();
  Eigen::Vector3d rot_euler_xyz_deg = Eigen::Vector3d::Zero();
  // The model its ECEF is on when the file states it (skyreg's own, as its eval NPZ do: earth_wgs84 /
  // mean_earth_radius_m); SkyReg-Bench's frames state none (they are on the sphere).
  std::optional<geo::EarthModel> earth;
  int width() const { return depth.cols; }
  int height() const { return depth.rows; }
  camera::PinholeCamera camera() const;
};

struct EvalNpz {  // Urban Eval_NPZ
  LatLonMap gps;  // lat_deg, lon_deg, alt_m, valid_mask
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Matrix4d cam2world = Eigen::Matrix4d::Identity();
  double mean_earth_radius_m = geo::kSkyRegEarthRadiusM;
  bool wgs84 = false;  // skyreg's own files made with --earth wgs84 say so (key 'earth_wgs84')
  geo::EarthModel earth() const {
    return wgs84 ? geo::EarthModel::wgs84() : geo::EarthModel::sphere(mean_earth_radius_m);
  }
  camera::PinholeCamera camera() const;
  // The file of a rendered or ray-cast view: its map, camera and Earth model (the inverse of
  // camera() and earth()).
  static EvalNpz of_view(const LatLonMap& gps, const camera::PinholeCamera& cam, const geo::EarthModel& earth);
};

FrameNpz read_frame_npz(const std::string& path);
// Refuses a frame that states another Earth model than `earth` (its points would be tens of km off).
void check_frame_earth(const FrameNpz& f, const std::string& path, const geo::EarthModel& earth);
void write_frame_npz(const std::string& path, const FrameNpz& f, bool compress = true);
EvalNpz read_eval_npz(const std::string& path, bool with_alt = true);
// `depth` (metres along the optical axis), when given, is stored too as float32 'depth'.
void write_eval_npz(const std::string& path, const EvalNpz& e, bool compress = true,
                    const Raster<double>* depth = nullptr);

// Per-pixel lat/lon/alt of a frame: X_ecef = R X_cam + pos, then ECEF -> geodetic on `earth`.
LatLonMap gps_from_frame(const FrameNpz& f, const geo::EarthModel& earth, int threads = 0);

// Prediction layouts, in the reference evaluator's order: lat+lon | lat_deg+lon_deg | gps (H,W,>=2) |
// arr_0 (H,W,>=2); mask from valid_mask | valid | finite lat & lon.
LatLonMap read_prediction_npz(const std::string& path);
// A prediction as a GeoTIFF (or any raster GDAL reads): bands named lat and lon by their descriptions
// (lat_deg, latitude, ... as skyreg's latlon.tif and most writers name them; unnamed bands are refused,
// since their order is a guess), float32 or float64; the mask from a band named valid, else finite
// values that are not the nodata value.
LatLonMap read_prediction_raster(const std::string& path);
// Either of the above, by the file's content: a TIFF is read as a raster, anything else as an NPZ.
LatLonMap read_prediction(const std::string& path);
// The Earth model a prediction file states its lat/lon on (an NPZ's earth_wgs84 / mean_earth_radius_m,
// a GeoTIFF's SKYREG_LATLON_EARTH), or nullopt when it states none.
std::optional<geo::EarthModel> prediction_earth(const std::string& path);
// Ground truth for the evaluator: frame NPZ (lat/lon computed on `earth`; valid where depth is finite
// and > 0 and lat/lon finite) or eval NPZ (valid_mask & finite lat/lon). alt is left empty unless
// `with_alt` (then an eval NPZ is read whole, camera included, and must have alt_m).
// `camera`, if given, receives the file's camera when it has one read with it (a frame NPZ, or an
// eval NPZ with `with_alt`), else nullopt: the file is read once for both.
LatLonMap read_ground_truth_npz(const std::string& path, const geo::EarthModel& earth, bool with_alt = false,
                                std::optional<camera::PinholeCamera>* camera = nullptr);

// How well per-pixel lat/lon/alt agree with the file's own camera under an Earth model: convert to
// ECEF, project with K and inverse(cam2world), compare with the pixel grid (every `stride`-th pixel).
struct ReprojectionCheck {
  size_t checked = 0, behind = 0;  // points used, points behind the camera
  double median_px = 0, p95_px = 0;
};
ReprojectionCheck check_reprojection(const LatLonMap& gps, const camera::PinholeCamera& cam,
                                     const geo::EarthModel& earth, int stride = 4);

// Writes lat_deg, lon_deg, alt_m (when present) and valid_mask: a valid prediction file; with
// `earth`, also the Earth model its lat/lon/alt are on, as eval NPZ files say it ('earth_wgs84' or
// 'mean_earth_radius_m'), so that `eval` can refuse to compare it with a map on the other model.
void write_latlon_npz(const std::string& path, const LatLonMap& m, bool compress = true,
                      const geo::EarthModel* earth = nullptr);

// The Earth model a prediction or eval NPZ says its lat/lon are on ('earth_wgs84' true: WGS84;
// 'mean_earth_radius_m': that sphere); nullopt when it says none.
std::optional<geo::EarthModel> declared_earth(const NpzReader& z, const std::string& path);

}  // namespace skyreg::io
