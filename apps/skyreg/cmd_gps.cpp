// skyreg gps: per-pixel lat/lon/alt of a SkyReg frame NPZ (or the stored map of an eval NPZ).
#include <cmath>
#include <cstdio>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/io/skyreg_formats.hpp"

namespace skyreg::app {

namespace {
struct GpsOptions {
  std::string frame, out, earth;
  int threads = 0;
  bool store = false;
};

void print_summary(const std::string& out, const io::LatLonMap& m, const std::string& earth) {
  size_t valid = 0;
  double lat0 = INFINITY, lat1 = -INFINITY, lon0 = INFINITY, lon1 = -INFINITY;
  for (size_t i = 0; i < m.valid.size(); ++i) {
    if (!m.valid.data[i]) continue;
    ++valid;
    lat0 = std::min(lat0, m.lat.data[i]);
    lat1 = std::max(lat1, m.lat.data[i]);
    lon0 = std::min(lon0, m.lon.data[i]);
    lon1 = std::max(lon1, m.lon.data[i]);
  }
  std::printf("wrote %s: %dx%d, %zu valid pixels (%.1f%%), earth model %s\n", out.c_str(), m.cols(), m.rows(), valid,
              100.0 * double(valid) / double(std::max<size_t>(1, m.valid.size())), earth.c_str());
  if (valid) std::printf("lat %.7f .. %.7f deg, lon %.7f .. %.7f deg\n", lat0, lat1, lon0, lon1);
}

int run_gps(const GpsOptions& o) {
  io::NpzKind kind;
  {
    io::NpzReader z(o.frame);
    kind = io::classify_npz(z);
  }
  io::LatLonMap m;
  std::string earth_name;
  std::optional<geo::EarthModel> on;
  if (kind == io::NpzKind::Frame) {
    const io::FrameNpz f = io::read_frame_npz(o.frame);
    // The model the frame states (skyreg's own do), else --earth, else SkyReg's sphere.
    const geo::EarthModel earth =
        !o.earth.empty() ? geo::EarthModel::parse(o.earth) : f.earth ? *f.earth : geo::EarthModel::sphere();
    if (f.earth && f.earth->is_sphere() != earth.is_sphere())
      fail(o.frame, "its camera is in ECEF on " + f.earth->name() + "; --earth " + o.earth +
                        " would put its lat/lon tens of km off (leave --earth out)");
    m = io::gps_from_frame(f, earth, o.threads);
    earth_name = earth.name() + (f.earth && o.earth.empty() ? " (as the frame states)" : "");
    on = earth;
  } else if (kind == io::NpzKind::Eval) {
    const io::EvalNpz e = io::read_eval_npz(o.frame);
    const geo::EarthModel file_earth = e.earth();
    if (!o.earth.empty() && geo::EarthModel::parse(o.earth).name() != file_earth.name())
      fail(o.frame, "eval NPZ stores lat/lon on " + file_earth.name() + "; --earth " + o.earth +
                        " would silently mix Earth models (leave --earth out)");
    m = e.gps;
    earth_name = file_earth.name() + " (as stored)";
    on = file_earth;
  } else {
    fail(o.frame, "not a SkyReg frame or eval NPZ (" + io::npz_kind_name(kind) + ")");
  }
  io::write_latlon_npz(o.out, m, !o.store, on ? &*on : nullptr);
  print_summary(o.out, m, earth_name);
  return 0;
}
}  // namespace

void add_gps_command(CLI::App& app, Runner& run) {
  auto o = std::make_shared<GpsOptions>();
  CLI::App* c = app.add_subcommand("gps", "Per-pixel lat/lon/alt from a SkyReg frame NPZ or eval NPZ");
  c->add_option("--frame", o->frame, "frame NPZ (depth, fov_vertical, pos_ecef, rot_euler_xyz_deg) or eval NPZ")
      ->required();
  c->add_option("--out", o->out, "output NPZ: lat_deg, lon_deg, alt_m, valid_mask (a valid prediction file)")
      ->required();
  c->add_option("--earth", o->earth, "earth model for ECEF->geodetic: sphere (SkyReg, default), sphere:<R>, wgs84");
  c->add_option("--threads", o->threads, "worker threads (default: all cores)");
  c->add_flag("--store", o->store, "store arrays uncompressed (faster to read, larger)");
  c->callback([o, &run] { run = [o] { return run_gps(*o); }; });
}

}  // namespace skyreg::app
