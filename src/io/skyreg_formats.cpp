#include "skyreg/io/skyreg_formats.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "skyreg/camera/rotation.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/parallel.hpp"
#include "skyreg/io/geotiff.hpp"

namespace skyreg::io {

namespace {
bool has_all(const NpzReader& z, std::initializer_list<const char*> keys) {
  for (const char* k : keys)
    if (!z.has(k)) return false;
  return true;
}

template <int R, int C>
Eigen::Matrix<double, R, C> read_matrix(const NpzReader& z, const std::string& key) {
  const NdArray a = z.read(key);
  if (a.ndim() != 2 || a.shape[0] != R || a.shape[1] != C)
    fail(z.path(), "'" + key + "' must have shape (" + std::to_string(R) + ", " + std::to_string(C) + "), got " +
                       a.shape_string());
  Eigen::Matrix<double, R, C> m;
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) m(r, c) = a.at_f64(size_t(r) * C + c);
  return m;
}

Eigen::Vector3d read_vec3(const NpzReader& z, const std::string& key) {
  const NdArray a = z.read(key);
  if (a.numel() != 3) fail(z.path(), "'" + key + "' must hold 3 numbers, got shape " + a.shape_string());
  return {a.at_f64(0), a.at_f64(1), a.at_f64(2)};
}

double read_scalar(const NpzReader& z, const std::string& key) {
  const NdArray a = z.read(key);
  if (a.numel() != 1) fail(z.path(), "'" + key + "' must be a scalar, got shape " + a.shape_string());
  return a.at_f64(0);
}

Raster<double> read_raster(const NpzReader& z, const std::string& key) {
  try {
    return z.read_raster_f64(key);
  } catch (const Error& e) {
    const std::string m = e.what();
    if (m.rfind(z.path(), 0) == 0) throw;
    fail(z.path(), m);
  }
}

Raster<uint8_t> read_mask(const NpzReader& z, const std::string& key) {
  try {
    return z.read_mask(key);
  } catch (const Error& e) {
    const std::string m = e.what();
    if (m.rfind(z.path(), 0) == 0) throw;
    fail(z.path(), m);
  }
}

// (H, W, C>=2) array -> channels 0 and 1 as lat and lon.
// Degrees of a prediction: float32 or float64 (float16 rounds them to kilometres near the poles and
// to hundreds of metres anywhere; integers are whole degrees).
void check_degree_dtype(const NpzReader& z, const std::string& key) {
  const DType t = z.header(key).dtype;
  if (t == DType::F32 || t == DType::F64) return;
  fail(z.path(), "'" + key + "' is " + dtype_name(t) + ": lat/lon need float32 or float64 (" +
                     (dtype_is_float(t) ? "16-bit floats round degrees to hundreds of metres" : "integers are whole degrees") + ")");
}

void split_gps(const NpzReader& z, const std::string& key, LatLonMap& m) {
  check_degree_dtype(z, key);
  const NdArray a = z.read(key);
  if (a.ndim() != 3 || a.shape[2] < 2 || a.shape[0] > (1 << 30) || a.shape[1] > (1 << 30))
    fail(z.path(), "'" + key + "' must have shape (H, W, >=2) with lat, lon first, got " + a.shape_string());
  if (a.shape[0] <= 3 && a.shape[2] > 3)  // (2, H, W): numpy's channels-first stack read as a 2-row image
    fail(z.path(), "'" + key + "' has shape " + a.shape_string() + ", channels first; expected (H, W, 2) with lat, lon "
                   "last (np.stack([lat, lon], axis=-1))");
  const int rows = int(a.shape[0]), cols = int(a.shape[1]);
  const size_t ch = size_t(a.shape[2]);
  m.lat = Raster<double>(rows, cols);
  m.lon = Raster<double>(rows, cols);
  for (size_t i = 0; i < m.lat.size(); ++i) {
    m.lat.data[i] = a.at_f64(i * ch);
    m.lon.data[i] = a.at_f64(i * ch + 1);
  }
}

void check_same_shape(const std::string& path, const Raster<double>& a, const char* an, int rows, int cols,
                      const char* bn) {
  if (!a.same_shape(rows, cols))
    fail(path, std::string("shape mismatch: '") + an + "' is (" + std::to_string(a.rows) + ", " +
                   std::to_string(a.cols) + ") but '" + bn + "' is (" + std::to_string(rows) + ", " +
                   std::to_string(cols) + ")");
}

NdArray mask_array(const Raster<uint8_t>& m) {
  NdArray a(DType::Bool, {m.rows, m.cols});
  for (size_t i = 0; i < m.size(); ++i) a.bytes[i] = m.data[i] ? 1 : 0;
  return a;
}

template <class M>
NdArray matrix_array(const M& m) {
  std::vector<double> v;  // float64: SkyReg's float32 cam2world alone costs ~3 px (ECEF metres need 8 digits)
  for (int r = 0; r < m.rows(); ++r)
    for (int c = 0; c < m.cols(); ++c) v.push_back(m(r, c));
  return NdArray::from_vector(v, {m.rows(), m.cols()});
}
}  // namespace

std::string npz_kind_name(NpzKind k) {
  switch (k) {
    case NpzKind::Frame: return "SkyReg frame NPZ (depth + camera)";
    case NpzKind::Eval: return "SkyReg eval NPZ (per-pixel lat/lon/alt + camera)";
    case NpzKind::Prediction: return "lat/lon prediction NPZ";
    case NpzKind::Unknown: break;
  }
  return "NPZ of unknown layout";
}

NpzKind classify_npz(const NpzReader& z) {
  if (has_all(z, {"depth", "fov_vertical", "pos_ecef", "rot_euler_xyz_deg"})) return NpzKind::Frame;
  if (has_all(z, {"lat_deg", "lon_deg", "intrinsics", "cam2world"})) return NpzKind::Eval;
  if (has_all(z, {"lat", "lon"}) || has_all(z, {"lat_deg", "lon_deg"}) || z.has("gps")) return NpzKind::Prediction;
  if (z.has("arr_0") && z.header("arr_0").shape.size() == 3 && z.header("arr_0").shape[2] >= 2)
    return NpzKind::Prediction;
  return NpzKind::Unknown;
}

camera::PinholeCamera FrameNpz::camera() const {
  return camera::PinholeCamera::from_vertical_fov(width(), height(), fov_vertical_deg,
                                                  camera::rotation_from_euler_xyz_intrinsic_deg(rot_euler_xyz_deg),
                                                  pos_ecef);
}

camera::PinholeCamera EvalNpz::camera() const {
  camera::PinholeCamera c;
  c.width = gps.cols();
  c.height = gps.rows();
  c.K = K;
  c.cam2world = cam2world;
  return c;
}

namespace {
// The Earth model a file's lat/lon or ECEF are on, as declared_earth reads it back.
void add_declared_earth(NpzWriter& w, const geo::EarthModel& earth) {
  if (earth.is_sphere()) {
    w.add("mean_earth_radius_m", NdArray::scalar(earth.equatorial_radius_m()));
  } else {
    NdArray flag(DType::Bool, {});
    flag.bytes[0] = 1;
    w.add("earth_wgs84", flag);
  }
}
}  // namespace

void check_frame_earth(const FrameNpz& f, const std::string& path, const geo::EarthModel& earth) {
  if (f.earth && f.earth->is_sphere() != earth.is_sphere())
    fail(path, "stores its camera in ECEF on " + f.earth->name() + "; --earth " + earth.name() +
                   " would put its points tens of km off (give --earth " + f.earth->name() + ")");
}

FrameNpz read_frame_npz(const std::string& path) {
  NpzReader z(path);
  for (const char* k : {"depth", "fov_vertical", "pos_ecef", "rot_euler_xyz_deg"})
    if (!z.has(k))
      fail(path, std::string("not a SkyReg frame NPZ: missing array '") + k + "' (a frame holds depth (H, W) in metres "
                 "along the optical axis, fov_vertical in degrees, pos_ecef (3) in metres and rot_euler_xyz_deg (3), "
                 "camera-to-world, OpenCV axes; its principal point is the image centre)");
  FrameNpz f;
  f.depth = read_raster(z, "depth");
  f.fov_vertical_deg = read_scalar(z, "fov_vertical");
  f.pos_ecef = read_vec3(z, "pos_ecef");
  f.rot_euler_xyz_deg = read_vec3(z, "rot_euler_xyz_deg");
  if (z.has("width") && z.has("height")) {
    const double w = read_scalar(z, "width"), h = read_scalar(z, "height");
    if (w != f.width() || h != f.height())
      fail(path, "depth shape (" + std::to_string(f.height()) + ", " + std::to_string(f.width()) +
                     ") does not match height/width (" + std::to_string(int64_t(h)) + ", " +
                     std::to_string(int64_t(w)) + ")");
  }
  if (f.depth.empty()) fail(path, "depth map is empty");
  if (!(std::isfinite(f.fov_vertical_deg) && f.fov_vertical_deg > 0 && f.fov_vertical_deg < 180))
    fail(path, "fov_vertical must be in (0, 180) degrees, got " + std::to_string(f.fov_vertical_deg));
  if (!f.pos_ecef.allFinite()) fail(path, "pos_ecef contains NaN or infinity");
  if (!f.rot_euler_xyz_deg.allFinite()) fail(path, "rot_euler_xyz_deg contains NaN or infinity");
  f.earth = declared_earth(z, path);
  // A camera stated twice must agree: K and cam2world are not read (the camera is fov_vertical,
  // pos_ecef and rot_euler_xyz_deg, principal point at the centre), so another principal point, say
  // of a cropped view, would be silently replaced.
  const camera::PinholeCamera cam = f.camera();
  for (const char* k : {"intrinsics", "K"}) {
    if (!z.has(k)) continue;
    const Eigen::Matrix3d K = read_matrix<3, 3>(z, k);
    if (!((K - cam.K).cwiseAbs().maxCoeff() <= 0.5))
      fail(path, std::string("its '") + k + "' (fx " + std::to_string(K(0, 0)) + ", cx " + std::to_string(K(0, 2)) +
                     ", cy " + std::to_string(K(1, 2)) + ") is not the camera its fov_vertical gives (fx " +
                     std::to_string(cam.K(0, 0)) + ", cx " + std::to_string(cam.K(0, 2)) + ", cy " +
                     std::to_string(cam.K(1, 2)) + "): a frame's principal point is the image centre, so this view "
                     "cannot be described by one (crop or pad it to centre its principal point)");
  }
  if (z.has("cam2world")) {
    const Eigen::Matrix4d P = read_matrix<4, 4>(z, "cam2world");
    const double dr = (P.topLeftCorner<3, 3>() - cam.cam2world.topLeftCorner<3, 3>()).cwiseAbs().maxCoeff();
    const double dt = (P.topRightCorner<3, 1>() - cam.cam2world.topRightCorner<3, 1>()).norm();
    if (!(dr <= 1e-4 && dt <= 0.01))
      fail(path, "its 'cam2world' is not the camera of pos_ecef and rot_euler_xyz_deg (" + std::to_string(dt) +
                     " m and a rotation apart): world-to-camera, or another convention?");
  }
  return f;
}

void write_frame_npz(const std::string& path, const FrameNpz& f, bool compress) {
  NpzWriter w(path, compress);
  std::vector<float> depth(f.depth.data.begin(), f.depth.data.end());
  w.add("depth", NdArray::from_vector(depth, {f.height(), f.width()}));
  w.add("width", NdArray::from_vector(std::vector<int64_t>{f.width()}, {}));
  w.add("height", NdArray::from_vector(std::vector<int64_t>{f.height()}, {}));
  w.add("fov_vertical", NdArray::scalar(f.fov_vertical_deg));
  w.add("pos_ecef", NdArray::from_vector(std::vector<double>{f.pos_ecef.x(), f.pos_ecef.y(), f.pos_ecef.z()}, {3}));
  w.add("rot_euler_xyz_deg", NdArray::from_vector(std::vector<double>{f.rot_euler_xyz_deg.x(), f.rot_euler_xyz_deg.y(),
                                                                       f.rot_euler_xyz_deg.z()},
                                                   {3}));
  if (f.earth) add_declared_earth(w, *f.earth);
  w.close();
}

EvalNpz EvalNpz::of_view(const LatLonMap& gps, const camera::PinholeCamera& cam, const geo::EarthModel& earth) {
  EvalNpz e;
  e.gps = gps;
  e.K = cam.K;
  e.cam2world = cam.cam2world;
  e.wgs84 = !earth.is_sphere();
  if (earth.is_sphere()) e.mean_earth_radius_m = earth.equatorial_radius_m();
  return e;
}

EvalNpz read_eval_npz(const std::string& path, bool with_alt) {
  NpzReader z(path);
  for (const char* k : {"lat_deg", "lon_deg", "intrinsics", "cam2world"})
    if (!z.has(k)) fail(path, std::string("not a SkyReg eval NPZ: missing array '") + k + "'");
  EvalNpz e;
  e.gps.lat = read_raster(z, "lat_deg");
  e.gps.lon = read_raster(z, "lon_deg");
  check_same_shape(path, e.gps.lon, "lon_deg", e.gps.rows(), e.gps.cols(), "lat_deg");
  if (with_alt && z.has("alt_m")) {
    e.gps.alt = read_raster(z, "alt_m");
    check_same_shape(path, e.gps.alt, "alt_m", e.gps.rows(), e.gps.cols(), "lat_deg");
  }
  if (z.has("valid_mask")) {
    e.gps.valid = read_mask(z, "valid_mask");
    if (!e.gps.valid.same_shape(e.gps.lat))
      fail(path, "shape mismatch: 'valid_mask' does not match 'lat_deg' " + std::to_string(e.gps.rows()) + "x" +
                     std::to_string(e.gps.cols()));
  } else {
    e.gps.valid = Raster<uint8_t>(e.gps.rows(), e.gps.cols(), 1);
  }
  e.K = read_matrix<3, 3>(z, "intrinsics");
  e.cam2world = read_matrix<4, 4>(z, "cam2world");
  if (z.has("mean_earth_radius_m")) e.mean_earth_radius_m = read_scalar(z, "mean_earth_radius_m");
  if (!(std::isfinite(e.mean_earth_radius_m) && e.mean_earth_radius_m > 0))
    fail(path, "mean_earth_radius_m must be a positive number");
  e.wgs84 = z.has("earth_wgs84") && read_scalar(z, "earth_wgs84") != 0;
  return e;
}

void write_eval_npz(const std::string& path, const EvalNpz& e, bool compress, const Raster<double>* depth) {
  NpzWriter w(path, compress);
  w.add("lat_deg", NdArray::from_raster(e.gps.lat));
  w.add("lon_deg", NdArray::from_raster(e.gps.lon));
  if (!e.gps.alt.empty()) w.add("alt_m", NdArray::from_raster(e.gps.alt));
  w.add("valid_mask", mask_array(e.gps.valid));
  w.add("intrinsics", matrix_array(e.K));
  w.add("cam2world", matrix_array(e.cam2world));
  add_declared_earth(w, e.earth());
  if (depth) {
    std::vector<float> d(depth->data.begin(), depth->data.end());
    w.add("depth", NdArray::from_vector(d, {depth->rows, depth->cols}));
  }
  w.close();
}

LatLonMap gps_from_frame(const FrameNpz& f, const geo::EarthModel& earth, int threads) {
  const camera::PinholeCamera cam = f.camera();
  const int W = f.width(), H = f.height();
  const Eigen::Matrix3d R = cam.rotation();
  const Eigen::Vector3d t = cam.center();
  const double fx = cam.K(0, 0), fy = cam.K(1, 1), cx = cam.K(0, 2), cy = cam.K(1, 2);
  LatLonMap m;
  m.lat = Raster<double>(H, W);
  m.lon = Raster<double>(H, W);
  m.alt = Raster<double>(H, W);
  m.valid = Raster<uint8_t>(H, W);
  const size_t n = size_t(H) * W;
  std::vector<double> xyz(3 * n);
  parallel_for_chunks(n, threads > 0 ? threads : default_thread_count(), [&](size_t b, size_t e) {
    for (size_t i = b; i < e; ++i) {
      const double z = f.depth.data[i];
      double* p = &xyz[3 * i];
      if (!(std::isfinite(z) && z > 0)) { p[0] = p[1] = p[2] = std::nan(""); continue; }
      const double u = double(i % W), v = double(i / W);
      const Eigen::Vector3d X = R * Eigen::Vector3d((u - cx) * z / fx, (v - cy) * z / fy, z) + t;
      p[0] = X.x(); p[1] = X.y(); p[2] = X.z();
    }
  });
  earth.to_geodetic(n, xyz.data(), m.lat.ptr(), m.lon.ptr(), m.alt.ptr(), threads);
  for (size_t i = 0; i < n; ++i)
    m.valid.data[i] = std::isfinite(f.depth.data[i]) && f.depth.data[i] > 0 && std::isfinite(m.lat.data[i]) &&
                      std::isfinite(m.lon.data[i]);
  return m;
}

namespace {
// A prediction's checks after its lat/lon are read: the mask's shape, and degrees in range where valid.
void check_prediction(const std::string& path, LatLonMap& m) {
  if (!m.lon.same_shape(m.lat))
    fail(path, "prediction lat/lon shapes differ: (" + std::to_string(m.lat.rows) + ", " + std::to_string(m.lat.cols) +
                   ") vs (" + std::to_string(m.lon.rows) + ", " + std::to_string(m.lon.cols) + ")");
  // Degrees in range where valid: a latitude past the pole is no place (radians pass this, and are
  // caught by their distance from the ground truth).
  size_t bad_lat = 0, bad_lon = 0;
  for (size_t i = 0; i < m.valid.size(); ++i) {
    if (!m.valid.data[i] || !std::isfinite(m.lat.data[i]) || !std::isfinite(m.lon.data[i])) continue;
    bad_lat += std::abs(m.lat.data[i]) > 90;
    bad_lon += m.lon.data[i] < -180 || m.lon.data[i] > 360;
  }
  if (bad_lat || bad_lon)
    fail(path, std::to_string(bad_lat) + " valid pixels have a latitude outside -90..90 and " + std::to_string(bad_lon) +
                   " a longitude outside -180..360 degrees (lat and lon swapped, or not degrees?)");
}

Raster<uint8_t> finite_mask(const LatLonMap& m) {
  Raster<uint8_t> v(m.lat.rows, m.lat.cols);
  for (size_t i = 0; i < v.size(); ++i) v.data[i] = std::isfinite(m.lat.data[i]) && std::isfinite(m.lon.data[i]);
  return v;
}
}  // namespace

LatLonMap read_prediction_npz(const std::string& path) {
  NpzReader z(path);
  LatLonMap m;
  if (z.has("lat") && z.has("lon")) {
    check_degree_dtype(z, "lat");
    check_degree_dtype(z, "lon");
    m.lat = read_raster(z, "lat");
    m.lon = read_raster(z, "lon");
  } else if (z.has("lat_deg") && z.has("lon_deg")) {
    check_degree_dtype(z, "lat_deg");
    check_degree_dtype(z, "lon_deg");
    m.lat = read_raster(z, "lat_deg");
    m.lon = read_raster(z, "lon_deg");
  } else if (z.has("gps")) {
    split_gps(z, "gps", m);
  } else if (z.has("arr_0") && z.header("arr_0").shape.size() == 3 && z.header("arr_0").shape[2] >= 2) {
    split_gps(z, "arr_0", m);
  } else {
    std::string keys;
    for (const auto& k : z.keys()) keys += (keys.empty() ? "" : ", ") + k;
    fail(path, "no lat/lon: expected lat+lon, lat_deg+lon_deg, gps or arr_0 (H,W,>=2); found [" + keys + "]");
  }
  if (!m.lon.same_shape(m.lat)) check_prediction(path, m);  // says how they differ
  const char* mask_key = z.has("valid_mask") ? "valid_mask" : z.has("valid") ? "valid" : nullptr;
  if (mask_key) {
    m.valid = read_mask(z, mask_key);
    if (!m.valid.same_shape(m.lat))
      fail(path, std::string("prediction valid mask '") + mask_key + "' shape (" + std::to_string(m.valid.rows) + ", " +
                     std::to_string(m.valid.cols) + ") does not match lat/lon (" + std::to_string(m.lat.rows) + ", " +
                     std::to_string(m.lat.cols) + ")");
  } else {
    m.valid = finite_mask(m);
  }
  check_prediction(path, m);
  return m;
}

LatLonMap read_prediction_raster(const std::string& path) {
  const GeoRaster r = read_georaster(path);
  const auto band_named = [&](std::initializer_list<const char*> names) -> int {
    for (size_t b = 0; b < r.band_names.size(); ++b) {
      const std::string n = lower_case(r.band_names[b]);
      for (const char* want : names)
        if (n == want) return int(b);
    }
    return -1;
  };
  const int lat = band_named({"lat", "lat_deg", "latitude", "latitude_deg"});
  const int lon = band_named({"lon", "lon_deg", "longitude", "longitude_deg", "lng"});
  if (lat < 0 || lon < 0) {
    std::string names;
    for (const auto& n : r.band_names) names += (names.empty() ? "'" : ", '") + n + "'";
    fail(path, "no bands named lat and lon (band descriptions: " + names + "); which band is which would be a guess "
               "(name them, e.g. with rasterio's set_band_description, or give an .npz with lat and lon)");
  }
  for (const int b : {lat, lon}) {
    const int depth = r.bands[size_t(b)].depth();
    if (depth != CV_32F && depth != CV_64F)
      fail(path, "band '" + r.band_names[size_t(b)] + "' holds integers: lat/lon need float32 or float64 (integers are "
                 "whole degrees)");
  }
  LatLonMap m;
  const auto to_raster = [&](int b) {
    cv::Mat d;
    r.bands[size_t(b)].convertTo(d, CV_64F);
    if (r.nodata) d.setTo(std::numeric_limits<double>::quiet_NaN(), no_data(r.bands[size_t(b)], r.nodata));
    Raster<double> out(r.height, r.width);
    for (int v = 0; v < r.height; ++v)
      std::copy(d.ptr<double>(v), d.ptr<double>(v) + r.width, out.data.begin() + ptrdiff_t(v) * r.width);
    return out;
  };
  m.lat = to_raster(lat);
  m.lon = to_raster(lon);
  m.valid = finite_mask(m);
  if (const int valid = band_named({"valid", "valid_mask", "mask"}); valid >= 0) {
    cv::Mat v;
    r.bands[size_t(valid)].convertTo(v, CV_64F);
    for (int y = 0; y < r.height; ++y)
      for (int x = 0; x < r.width; ++x) {
        const double a = v.at<double>(y, x);
        if (!(std::isfinite(a) && a != 0)) m.valid(y, x) = 0;
      }
  }
  if (r.mask_band)  // the file's own mask hides pixels too
    for (int y = 0; y < r.height; ++y)
      for (int x = 0; x < r.width; ++x)
        if (!r.bands.back().at<uint8_t>(y, x)) m.valid(y, x) = 0;
  check_prediction(path, m);
  return m;
}

LatLonMap read_prediction(const std::string& path) {
  if (is_tiff_file(path)) return read_prediction_raster(path);
  return read_prediction_npz(path);
}

std::optional<geo::EarthModel> prediction_earth(const std::string& path) {
  if (is_tiff_file(path)) {
    const std::string e = read_metadata_item(path, "SKYREG_LATLON_EARTH");
    if (e.empty()) return std::nullopt;
    try {
      return geo::EarthModel::parse(e);
    } catch (const Error&) {
      fail(path, "SKYREG_LATLON_EARTH is '" + e + "', not an Earth model skyreg knows (sphere, sphere:R, wgs84)");
    }
  }
  return declared_earth(NpzReader(path), path);
}

LatLonMap read_ground_truth_npz(const std::string& path, const geo::EarthModel& earth, bool with_alt,
                                std::optional<camera::PinholeCamera>* camera) {
  NpzKind kind;
  {
    NpzReader z(path);
    kind = classify_npz(z);
  }
  if (camera) camera->reset();
  LatLonMap m;
  if (kind == NpzKind::Frame) {
    const FrameNpz f = read_frame_npz(path);
    check_frame_earth(f, path, earth);
    m = gps_from_frame(f, earth, 1);
    if (!with_alt) m.alt = Raster<double>();
    if (camera) *camera = f.camera();
  } else if (with_alt && kind == NpzKind::Eval) {
    EvalNpz e = read_eval_npz(path, true);
    if (camera) *camera = e.camera();
    m = std::move(e.gps);
  } else if (kind == NpzKind::Eval || (kind == NpzKind::Prediction && NpzReader(path).has("lat_deg"))) {
    // Only what the protocol needs, like the reference: lat_deg, lon_deg and an optional valid_mask
    // (a camera, if present, is not read, so a damaged camera does not fail the evaluation).
    NpzReader z(path);
    if (!z.has("lon_deg")) fail(path, "missing array 'lon_deg'");
    m.lat = read_raster(z, "lat_deg");
    m.lon = read_raster(z, "lon_deg");
    check_same_shape(path, m.lon, "lon_deg", m.rows(), m.cols(), "lat_deg");
    if (z.has("valid_mask")) {
      m.valid = read_mask(z, "valid_mask");
      if (!m.valid.same_shape(m.lat)) fail(path, "shape mismatch: 'valid_mask' does not match 'lat_deg'");
    } else {
      m.valid = Raster<uint8_t>(m.rows(), m.cols(), 1);
    }
    if (m.lat.empty()) fail(path, "ground truth is empty (shape 0)");
    for (size_t i = 0; i < m.valid.size(); ++i)
      m.valid.data[i] = m.valid.data[i] && std::isfinite(m.lat.data[i]) && std::isfinite(m.lon.data[i]);
  } else {
    fail(path, "not a SkyReg ground-truth file (need a frame NPZ with depth/fov_vertical/pos_ecef/rot_euler_xyz_deg "
               "or lat_deg/lon_deg maps)");
  }
  return m;
}

ReprojectionCheck check_reprojection(const LatLonMap& gps, const camera::PinholeCamera& cam,
                                     const geo::EarthModel& earth, int stride) {
  if (gps.alt.empty()) fail("reprojection check needs per-pixel altitude");
  ReprojectionCheck c;
  std::vector<double> err;
  stride = std::max(1, stride);
  for (int v = 0; v < gps.rows(); v += stride)
    for (int u = 0; u < gps.cols(); u += stride) {
      if (!gps.valid(v, u)) continue;
      const geo::Geodetic g{gps.lat(v, u), gps.lon(v, u), gps.alt(v, u)};
      if (!(std::isfinite(g.lat_deg) && std::isfinite(g.lon_deg) && std::isfinite(g.alt_m))) continue;
      ++c.checked;
      const auto px = cam.project(earth.to_ecef(g));
      if (!px) { ++c.behind; continue; }
      err.push_back(std::hypot(px->x() - u, px->y() - v));
    }
  if (!err.empty()) {
    std::sort(err.begin(), err.end());
    c.median_px = err[err.size() / 2];
    c.p95_px = err[std::min(err.size() - 1, size_t(0.95 * double(err.size())))];
  } else {
    c.median_px = c.p95_px = std::numeric_limits<double>::infinity();
  }
  return c;
}

void write_latlon_npz(const std::string& path, const LatLonMap& m, bool compress, const geo::EarthModel* earth) {
  NpzWriter w(path, compress);
  w.add("lat_deg", NdArray::from_raster(m.lat));
  w.add("lon_deg", NdArray::from_raster(m.lon));
  if (!m.alt.empty()) w.add("alt_m", NdArray::from_raster(m.alt));
  w.add("valid_mask", mask_array(m.valid));
  if (earth) add_declared_earth(w, *earth);
  w.close();
}

std::optional<geo::EarthModel> declared_earth(const NpzReader& z, const std::string& path) {
  if (z.has("earth_wgs84") && read_scalar(z, "earth_wgs84") != 0) return geo::EarthModel::wgs84();
  if (!z.has("mean_earth_radius_m")) return std::nullopt;
  const double r = read_scalar(z, "mean_earth_radius_m");
  if (!(std::isfinite(r) && r > 0)) fail(path, "mean_earth_radius_m must be a positive number");
  return geo::EarthModel::sphere(r);
}

}  // namespace skyreg::io
