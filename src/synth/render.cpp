#include "skyreg/synth/render.hpp"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include "skyreg/core/parallel.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/synth/texture.hpp"

namespace skyreg::synth {

namespace {
// ENU unit vector towards the sun at azimuth `az` (from north, clockwise) and elevation `el`, radians.
Eigen::Vector3d sun_direction(double az, double el) {
  return {std::cos(el) * std::sin(az), std::cos(el) * std::cos(az), std::sin(el)};
}
}  // namespace

Lighting drone_lighting(uint64_t seed) {
  std::mt19937_64 rng(seed * 31 + 7);
  std::uniform_real_distribution<double> u(0, 1);
  Lighting l;
  const double az = u(rng) * 2 * M_PI, el = (35 + 40 * u(rng)) * M_PI / 180;
  l.sun = sun_direction(az, el);
  l.ambient = 0.3 + 0.15 * u(rng);
  l.gain = Eigen::Vector3d(1.0 + 0.1 * (u(rng) - 0.5), 1.0, 0.95 + 0.1 * (u(rng) - 0.5));
  l.haze = Eigen::Vector3d(0.72, 0.76, 0.82);
  l.haze_m = 2500 + 3000 * u(rng);
  return l;
}

Lighting satellite_lighting(uint64_t seed) {
  std::mt19937_64 rng(seed * 131 + 3);
  std::uniform_real_distribution<double> u(0, 1);
  Lighting l;
  const double az = u(rng) * 2 * M_PI, el = (45 + 30 * u(rng)) * M_PI / 180;
  l.sun = sun_direction(az, el);
  l.ambient = 0.45;
  l.gain = Eigen::Vector3d(0.9, 0.97, 1.08);  // cooler, flatter satellite colours
  l.haze = Eigen::Vector3d(0.62, 0.68, 0.78);
  l.haze_m = 9000;  // seen through the whole atmosphere: a constant veil, see render_tile
  return l;
}

Lighting satellite_lighting(uint64_t seed, const EpochGap& gap) {
  Lighting l = satellite_lighting(seed);
  if (gap.none()) return l;
  l.epoch = gap;
  std::mt19937_64 rng(seed * 977 + 5);  // its own draws: the same-epoch lighting above keeps its bytes
  std::uniform_real_distribution<double> u(0, 1);
  if (gap.sun_elevation_max_deg > 0) {
    const double az = u(rng) * 2 * M_PI;
    const double el = gap.sun_elevation_min_deg + (gap.sun_elevation_max_deg - gap.sun_elevation_min_deg) * u(rng);
    l.sun = sun_direction(az, el * M_PI / 180);
  }
  const double c = gap.colour_response;
  for (int i = 0; i < 3; ++i) l.gain[i] *= 1 + 0.2 * c * (u(rng) - 0.5);
  l.saturation = 1 - 0.35 * c * (0.3 + 0.7 * u(rng));
  return l;
}

cv::Vec3b encode_colour(const Eigen::Vector3d& c) {
  auto enc = [](double x) { return uint8_t(std::lround(255.0 * std::pow(std::clamp(x, 0.0, 1.0), 1 / 2.2))); };
  return cv::Vec3b(enc(c.z()), enc(c.y()), enc(c.x()));  // BGR
}

Renderer::Renderer(const World& world, const geo::EarthModel& earth, int threads)
    : world_(world),
      earth_(earth),
      frame_({world.location().lat_deg, world.location().lon_deg, world.location().ground_alt_m}, earth),
      scene_(world.mesh()),
      threads_(threads > 0 ? threads : default_thread_count()) {}

camera::PinholeCamera Renderer::camera_from_enu(const Eigen::Vector3d& c, const Eigen::Matrix3d& R,
                                                const Eigen::Matrix3d& K, int width, int height) const {
  camera::PinholeCamera cam;
  cam.width = width;
  cam.height = height;
  cam.K = K;
  cam.cam2world.setIdentity();
  cam.cam2world.topLeftCorner<3, 3>() = frame_.enu_to_ecef_rotation() * R;
  cam.cam2world.topRightCorner<3, 1>() = frame_.enu_to_ecef(c);
  return cam;
}

Eigen::Vector3d Renderer::shade(const raycast::Hit& h, const Eigen::Vector3d& dir, const Lighting& l) const {
  const Eigen::Vector3d albedo = surface_albedo(world_, h, l.texture_seed, l.capture, l.epoch);
  const Eigen::Vector3d n = h.normal.cast<double>();
  double diffuse = std::max(0.0, n.dot(l.sun));
  if (diffuse > 0 && l.shadows) {
    rays_.fetch_add(1, std::memory_order_relaxed);
    if (scene_.occluded(h.point + n * 0.05, l.sun)) diffuse = 0;
  }
  Eigen::Vector3d c = albedo * (l.ambient + (1 - l.ambient) * 1.15 * diffuse);
  c = c.cwiseProduct(l.gain);
  if (l.saturation != 1) c = Eigen::Vector3d::Constant(c.mean()) + l.saturation * (c - Eigen::Vector3d::Constant(c.mean()));
  const double f = 1 - std::exp(-h.t / l.haze_m);
  (void)dir;
  return c * (1 - f) + l.haze * f;
}

RenderedView Renderer::render(const camera::PinholeCamera& cam, const Lighting& light, int spp_side) const {
  RenderedView out;
  out.camera = cam;
  const int W = cam.width, H = cam.height;
  out.bgr = cv::Mat(H, W, CV_8UC3);
  out.depth = Raster<double>(H, W, std::nan(""));
  out.gps = io::LatLonMap::unknown(W, H);
  const Eigen::Matrix3d R = frame_.enu_to_ecef_rotation().transpose() * cam.rotation();  // camera -> ENU
  const Eigen::Vector3d c = frame_.ecef_to_enu(cam.center());
  const Eigen::Matrix3d Kinv = cam.K.inverse();
  const Eigen::Vector3d axis = R.col(2);
  spp_side = std::max(1, spp_side);
  parallel_for_each_index(size_t(H), threads_, [&](size_t row) {
    const int v = int(row);
    uint64_t rays = 0;
    for (int u = 0; u < W; ++u) {
      // Ground truth: the ray through the pixel centre.
      const Eigen::Vector3d d0 = (R * (Kinv * Eigen::Vector3d(u, v, 1))).normalized();
      const raycast::Hit h0 = scene_.intersect(c, d0);
      ++rays;
      if (h0.hit) {
        const geo::Geodetic g = earth_.to_geodetic(frame_.enu_to_ecef(h0.point));
        out.gps.lat(v, u) = g.lat_deg;
        out.gps.lon(v, u) = g.lon_deg;
        out.gps.alt(v, u) = g.alt_m;
        out.gps.valid(v, u) = 1;
        out.depth(v, u) = (h0.point - c).dot(axis);
      }
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (int sy = 0; sy < spp_side; ++sy)
        for (int sx = 0; sx < spp_side; ++sx) {
          const double du = (sx + 0.5) / spp_side - 0.5, dv = (sy + 0.5) / spp_side - 0.5;
          const Eigen::Vector3d d = (R * (Kinv * Eigen::Vector3d(u + du, v + dv, 1))).normalized();
          const raycast::Hit h = scene_.intersect(c, d);
          ++rays;
          sum += h.hit ? shade(h, d, light) : Eigen::Vector3d(0.62, 0.72, 0.88);  // sky
        }
      out.bgr.at<cv::Vec3b>(v, u) = encode_colour(sum / double(spp_side * spp_side));
    }
    rays_.fetch_add(rays, std::memory_order_relaxed);
  });
  return out;
}

OrthoTile Renderer::render_tile(int size_px, const Lighting& light, int spp_side, const std::string& crs) const {
  OrthoTile t;
  t.width = t.height = size_px;
  const double side = world_.preset().tile_m, R = geo::kSkyRegEarthRadiusM;
  const double lat0 = world_.location().lat_deg, lon0 = world_.location().lon_deg;
  spp_side = std::max(1, spp_side);
  // The grid: pixel (u, v)'s sample (du, dv) (offsets from its centre, in pixels) -> lat/lon.
  std::unique_ptr<geo::SharedCrsTransform> to_lonlat;
  if (crs.empty()) {
    t.dlat = side / (R * M_PI / 180) / size_px;
    t.dlon = t.dlat / std::cos(lat0 * M_PI / 180);
    t.lat_top = lat0 + t.dlat * size_px / 2;
    t.lon_left = lon0 - t.dlon * size_px / 2;
    t.geotransform = {t.lon_left, t.dlon, 0, t.lat_top, 0, -t.dlat};
  } else {
    const geo::CrsDescription d = geo::describe_crs(crs);
    to_lonlat = std::make_unique<geo::SharedCrsTransform>(d.horizontal_wkt);
    const Eigen::Vector3d c = to_lonlat->inverse(Eigen::Vector3d(lon0, lat0, 0));
    // Pixels of side/size_px metres: in the CRS's unit (degrees on the sphere for a geographic one).
    const double px = side / size_px / (d.geographic ? R * M_PI / 180 : d.linear_unit_m);
    const double px_x = d.geographic ? px / std::cos(lat0 * M_PI / 180) : px;
    t.geotransform = {c.x() - px_x * size_px / 2, px_x, 0, c.y() + px * size_px / 2, 0, -px};
    t.crs = crs;
  }
  const int n = spp_side * spp_side + 1;  // the centre, then the colour samples
  const auto sample_offset = [&](int k, double& du, double& dv) {
    if (k == 0) {
      du = dv = 0;
      return;
    }
    const int sx = (k - 1) % spp_side, sy = (k - 1) / spp_side;
    du = (sx + 0.5) / spp_side - 0.5;
    dv = (sy + 0.5) / spp_side - 0.5;
  };
  t.bgr = cv::Mat(size_px, size_px, CV_8UC3);
  t.gps.lat = Raster<double>(size_px, size_px);
  t.gps.lon = Raster<double>(size_px, size_px);
  t.gps.alt = Raster<double>(size_px, size_px, std::nan(""));
  t.gps.valid = Raster<uint8_t>(size_px, size_px, 0);
  const double top = world_.location().ground_alt_m + world_.max_height_m() + 50;
  const Eigen::Matrix3d to_enu = frame_.enu_to_ecef_rotation().transpose();
  // A vertical ray at (lat, lon): from high above, down the ellipsoid normal, so every point on it
  // has that latitude and longitude (true ortho).
  auto vertical_hit = [&](double lat, double lon) {
    const Eigen::Vector3d o = frame_.ecef_to_enu(earth_.to_ecef({lat, lon, top}));
    const double p = lat * M_PI / 180, l = lon * M_PI / 180;
    const Eigen::Vector3d down = -(to_enu * Eigen::Vector3d(std::cos(p) * std::cos(l), std::cos(p) * std::sin(l),
                                                            std::sin(p)));
    return std::make_pair(scene_.intersect(o, down), down);
  };
  parallel_for_each_index(size_t(size_px), threads_, [&](size_t row) {
    const int v = int(row);
    uint64_t rays = 0;
    // Every sample's lat/lon of the row: on a lat/lon grid directly (as before), else one PROJ call.
    std::vector<double> lons(size_t(size_px) * n), lats(lons.size());
    const auto& g = t.geotransform;
    for (int u = 0; u < size_px; ++u)
      for (int k = 0; k < n; ++k) {
        double du, dv;
        sample_offset(k, du, dv);
        const size_t i = size_t(u) * n + size_t(k);
        if (!to_lonlat) {
          const double lat = t.lat_top - (v + 0.5) * t.dlat, lon = t.lon_left + (u + 0.5) * t.dlon;
          lats[i] = lat - dv * t.dlat;
          lons[i] = lon + du * t.dlon;
        } else {
          const double c = u + 0.5 + du, r = v + 0.5 + dv;
          lons[i] = g[0] + c * g[1] + r * g[2];
          lats[i] = g[3] + c * g[4] + r * g[5];
        }
      }
    if (to_lonlat) to_lonlat->forward(lons.size(), lons.data(), lats.data(), nullptr);
    for (int u = 0; u < size_px; ++u) {
      const double lat = lats[size_t(u) * n], lon = lons[size_t(u) * n];
      t.gps.lat(v, u) = lat;
      t.gps.lon(v, u) = lon;
      const auto [h0, d0] = vertical_hit(lat, lon);
      ++rays;
      if (h0.hit) {
        t.gps.alt(v, u) = earth_.to_geodetic(frame_.enu_to_ecef(h0.point)).alt_m;
        t.gps.valid(v, u) = 1;
      }
      Eigen::Vector3d sum = Eigen::Vector3d::Zero();
      for (int k = 1; k < n; ++k) {
        const auto [h, d] = vertical_hit(lats[size_t(u) * n + size_t(k)], lons[size_t(u) * n + size_t(k)]);
        ++rays;
        raycast::Hit hh = h;
        hh.t = 600;  // the satellite looks through the atmosphere: uniform veil, not per-pixel distance
        sum += h.hit ? shade(hh, d, light) : light.haze;
      }
      t.bgr.at<cv::Vec3b>(v, u) = encode_colour(sum / double(spp_side * spp_side));
    }
    rays_.fetch_add(rays, std::memory_order_relaxed);
  });
  return t;
}

}  // namespace skyreg::synth
