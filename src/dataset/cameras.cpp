#include "skyreg/dataset/cameras.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>
#include <sstream>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/io/json.hpp"

namespace skyreg::dataset {

namespace {
constexpr double kDeg = M_PI / 180;


std::string trim(const std::string& s) {
  const size_t b = s.find_first_not_of(" \t\r\n"), e = s.find_last_not_of(" \t\r\n");
  return b == std::string::npos ? "" : s.substr(b, e - b + 1);
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  for (std::string f; std::getline(ss, f, ',');) out.push_back(trim(f));
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

bool parse_number(const std::string& s, double& v) {
  if (s.empty()) return false;
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(v);
}

// Non-empty lines that are not comments, with their 1-based line numbers.
std::vector<std::pair<int, std::string>> data_lines(const std::string& path) {
  std::vector<std::pair<int, std::string>> out;
  std::stringstream ss(read_text_file(path));
  int n = 0;
  for (std::string line; std::getline(ss, line);) {
    ++n;
    line = trim(line);
    if (!line.empty() && line[0] != '#') out.emplace_back(n, line);
  }
  return out;
}

// Checked as doubles before the conversion: a width of 1e30 must be an error, not an int overflow.
void check_size(const std::string& where, double w, double h) {
  if (!(w >= 16 && h >= 16 && w <= 8192 && h <= 8192) || w != std::floor(w) || h != std::floor(h)) {
    char got[64];
    std::snprintf(got, sizeof got, "%gx%g", w, h);
    fail(where, std::string("image size must be whole pixels between 16x16 and 8192x8192, got ") + got);
  }
}

void check_name(const std::string& where, const std::string& name) {
  if (name.empty() || name == "." || name == ".." || name.find_first_of("/\\") != std::string::npos)
    fail(where, "camera name '" + name + "' cannot be a file name");
}

camera::PinholeCamera from_pose_values(const std::string& where, const std::map<std::string, double>& v, int w,
                                       int h, const geo::EarthModel& earth) {
  for (const char* k : {"lat", "lon", "alt", "yaw", "pitch", "fov"})
    if (!v.count(k)) fail(where, std::string("missing '") + k + "'");
  const double lat = v.at("lat"), fov = v.at("fov");
  if (std::abs(lat) > 90) fail(where, "latitude " + std::to_string(lat) + " is outside [-90, 90]");
  if (!(fov > 0 && fov < 180)) fail(where, "vertical field of view must be in (0, 180) degrees");
  const double roll = v.count("roll") ? v.at("roll") : 0.0;
  return camera_from_attitude({lat, v.at("lon"), v.at("alt")}, v.at("yaw"), v.at("pitch"), roll, fov, w, h, earth);
}

template <int R, int C>
Eigen::Matrix<double, R, C> json_matrix(const std::string& where, const nlohmann::json& j, const char* key) {
  std::vector<double> flat;
  auto add = [&](const nlohmann::json& x) {
    if (!x.is_number()) fail(where, std::string("'") + key + "' holds a value that is not a number");
    flat.push_back(x.get<double>());
  };
  for (const auto& row : j)
    if (row.is_array()) {
      for (const auto& x : row) add(x);
    } else {
      add(row);
    }
  if (!j.is_array() || flat.size() != size_t(R * C))
    fail(where, std::string("'") + key + "' must be " + std::to_string(R) + "x" + std::to_string(C) + " numbers");
  Eigen::Matrix<double, R, C> m;
  for (int r = 0; r < R; ++r)
    for (int c = 0; c < C; ++c) m(r, c) = flat[size_t(r * C + c)];
  if (!m.allFinite()) fail(where, std::string("'") + key + "' is not finite");
  return m;
}

std::vector<QueryCamera> read_json_cameras(const std::string& path, const geo::EarthModel& earth, int dw, int dh) {
  const nlohmann::json doc = io::read_json(path);
  const nlohmann::json& list = doc.is_object() && doc.contains("cameras") ? doc.at("cameras") : doc;
  if (!list.is_array()) fail(path, "expected an array of cameras, or {\"cameras\": [...]}");
  std::vector<QueryCamera> out;
  for (size_t i = 0; i < list.size(); ++i) {
    const nlohmann::json& c = list[i];
    const std::string where = path + ": camera " + std::to_string(i);
    if (!c.is_object()) fail(where, "not an object");
    char def[32];
    std::snprintf(def, sizeof def, "camera_%03zu", i);
    QueryCamera q;
    q.name = c.contains("name") && c["name"].is_string() ? c["name"].get<std::string>() : std::string(def);
    q.tile = c.contains("tile") && c["tile"].is_string() ? c["tile"].get<std::string>() : "";
    auto number = [&](const char* k, double& v) {
      if (!c.contains(k)) return false;
      if (!c[k].is_number() || !std::isfinite(c[k].get<double>())) fail(where, std::string("'") + k + "' is not a number");
      v = c[k].get<double>();
      return true;
    };
    double w = dw, h = dh;
    number("width", w);
    number("height", h);
    check_size(where, w, h);
    if (c.contains("cam2world")) {
      if (!c.contains("K")) fail(where, "'cam2world' needs 'K' too");
      q.camera.width = int(w);
      q.camera.height = int(h);
      q.camera.cam2world = json_matrix<4, 4>(where, c["cam2world"], "cam2world");
      q.camera.K = json_matrix<3, 3>(where, c["K"], "K");
    } else {
      std::map<std::string, double> v;
      for (const char* k : {"lat", "lon", "alt", "yaw", "pitch", "roll", "fov"}) {
        double x = 0;
        if (number(k, x)) v[k] = x;
      }
      q.camera = from_pose_values(where, v, int(w), int(h), earth);
    }
    out.push_back(std::move(q));
  }
  return out;
}

std::vector<QueryCamera> read_csv_cameras(const std::string& path, const geo::EarthModel& earth, int dw, int dh) {
  const auto lines = data_lines(path);
  if (lines.empty()) fail(path, "no cameras (the file is empty)");
  std::vector<std::string> header = split_csv(lines[0].second);
  for (auto& h : header) h = lower_case(h);
  const std::set<std::string> known = {"name", "lat", "lon", "alt", "yaw", "pitch", "roll", "fov", "width", "height", "tile"};
  for (const auto& h : header)
    if (!known.count(h))
      fail(path + ":" + std::to_string(lines[0].first),
           "unknown column '" + h + "' (the header names: name, lat, lon, alt, yaw, pitch, roll, fov, width, height, tile)");
  std::vector<QueryCamera> out;
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::string where = path + ":" + std::to_string(lines[i].first);
    const std::vector<std::string> f = split_csv(lines[i].second);
    if (f.size() != header.size())
      fail(where, std::to_string(f.size()) + " fields but the header has " + std::to_string(header.size()));
    char def[32];
    std::snprintf(def, sizeof def, "camera_%03zu", i - 1);
    QueryCamera q;
    q.name = def;
    std::map<std::string, double> v;
    for (size_t k = 0; k < f.size(); ++k) {
      if (header[k] == "name") {
        q.name = f[k];
      } else if (header[k] == "tile") {
        q.tile = f[k];
      } else {
        double x = 0;
        if (!parse_number(f[k], x)) fail(where, "column '" + header[k] + "': '" + f[k] + "' is not a number");
        v[header[k]] = x;
      }
    }
    const double wd = v.count("width") ? v["width"] : dw, hd = v.count("height") ? v["height"] : dh;
    check_size(where, wd, hd);
    const int w = int(wd), h = int(hd);
    q.camera = from_pose_values(where, v, w, h, earth);
    out.push_back(std::move(q));
  }
  return out;
}
}  // namespace

Eigen::Matrix3d attitude_to_enu(double yaw_deg, double pitch_deg, double roll_deg) {
  const double y = yaw_deg * kDeg, p = pitch_deg * kDeg, r = roll_deg * kDeg;
  const Eigen::Vector3d forward(std::cos(p) * std::sin(y), std::cos(p) * std::cos(y), -std::sin(p));
  // Right stays horizontal (no roll yet), so the heading defines it even when looking straight down.
  const Eigen::Vector3d right(std::cos(y), -std::sin(y), 0);
  const Eigen::Vector3d down = forward.cross(right);
  Eigen::Matrix3d M;
  M << right, down, forward;
  return M * Eigen::AngleAxisd(r, Eigen::Vector3d::UnitZ()).toRotationMatrix();
}

camera::PinholeCamera camera_from_attitude(const geo::Geodetic& position, double yaw_deg, double pitch_deg,
                                           double roll_deg, double fov_vertical_deg, int width, int height,
                                           const geo::EarthModel& earth) {
  const geo::EnuFrame enu(position, earth);
  camera::PinholeCamera cam = camera::PinholeCamera::from_vertical_fov(
      width, height, fov_vertical_deg, enu.enu_to_ecef_rotation() * attitude_to_enu(yaw_deg, pitch_deg, roll_deg),
      enu.origin_ecef());
  cam.K(0, 2) = (width - 1) / 2.0;  // from_vertical_fov has the SkyReg frame files' W/2
  cam.K(1, 2) = (height - 1) / 2.0;
  return cam;
}

std::vector<QueryCamera> read_camera_file(const std::string& path, const geo::EarthModel& earth, int default_width,
                                          int default_height) {
  if (!path_exists(path)) fail(path, "no such file");
  const bool json = lower_case(path).size() > 5 && lower_case(path).substr(path.size() - 5) == ".json";
  std::vector<QueryCamera> cams = json ? read_json_cameras(path, earth, default_width, default_height)
                                       : read_csv_cameras(path, earth, default_width, default_height);
  std::set<std::string> names;
  for (const auto& c : cams) {
    check_name(path, c.name);
    if (!names.insert(c.name).second) fail(path, "two cameras are named '" + c.name + "'");
    if (const std::string p = c.camera.problem(); !p.empty()) fail(path, "camera '" + c.name + "': " + p);
  }
  return cams;
}

std::vector<geo::Geodetic> read_points_csv(const std::string& path) {
  if (!path_exists(path)) fail(path, "no such file");
  const auto lines = data_lines(path);
  if (lines.empty()) fail(path, "no points (the file is empty)");
  std::vector<std::string> first = split_csv(lines[0].second);
  int lat_col = -1, lon_col = -1;
  size_t start = 1;
  double x = 0;
  if (first.size() >= 2 && parse_number(first[0], x) && parse_number(first[1], x)) {
    lat_col = 0;  // no header: lat, lon
    lon_col = 1;
    start = 0;
  } else {
    for (size_t k = 0; k < first.size(); ++k) {
      const std::string h = lower_case(first[k]);
      if (h == "lat" || h == "latitude") lat_col = int(k);
      if (h == "lon" || h == "lng" || h == "longitude") lon_col = int(k);
    }
    if (lat_col < 0 || lon_col < 0) fail(path + ":" + std::to_string(lines[0].first), "the header names no lat and lon columns");
  }
  std::vector<geo::Geodetic> out;
  for (size_t i = start; i < lines.size(); ++i) {
    const std::vector<std::string> f = split_csv(lines[i].second);
    const std::string where = path + ":" + std::to_string(lines[i].first);
    geo::Geodetic g;
    if (size_t(std::max(lat_col, lon_col)) >= f.size()) fail(where, "too few fields");
    if (!parse_number(f[size_t(lat_col)], g.lat_deg) || !parse_number(f[size_t(lon_col)], g.lon_deg))
      fail(where, "lat and lon must be numbers");
    if (std::abs(g.lat_deg) > 90) fail(where, "latitude outside [-90, 90]");
    out.push_back(g);
  }
  return out;
}

}  // namespace skyreg::dataset
