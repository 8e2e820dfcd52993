#include "skyreg/synth/generator.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <random>

#include <opencv2/imgproc.hpp>

#include "skyreg/camera/rotation.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/progress.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/synth/cameras.hpp"
#include "skyreg/synth/render.hpp"

namespace fs = std::filesystem;

namespace skyreg::synth {

namespace {
void write_tile(const OrthoTile& t, const fs::path& dir) {
  io::GeoRaster rgb;
  rgb.width = t.width;
  rgb.height = t.height;
  rgb.geotransform = t.geotransform;
  rgb.has_geotransform = true;
  // The grid's lat/lon are those of the data's Earth model (the SkyReg sphere by default), labelled
  // with the usual geographic CRS so GIS tools place the tile (or with the CRS of --tile-crs, whose
  // coordinates PROJ took to those lat/lon).
  rgb.crs_wkt = t.crs;
  std::vector<cv::Mat> ch;
  cv::split(t.bgr, ch);
  rgb.bands = {ch[2], ch[1], ch[0]};
  rgb.band_names = {"red", "green", "blue"};
  io::write_geotiff((dir / "tile.tif").string(), rgb);
  io::GeoRaster dsm = rgb;
  // Heights in metres, or in the unit of the CRS's vertical part (US survey feet for NAVD88 (ftUS),
  // as US state-plane products have them); the band says which.
  double unit_m = 1;
  std::string unit = "metre";
  if (t.crs != "EPSG:4326") {
    const geo::CrsDescription d = geo::describe_crs(t.crs);
    if (d.vertical_unit_m > 0) {
      unit_m = d.vertical_unit_m;
      unit = d.vertical_unit;
    }
  }
  cv::Mat alt(t.height, t.width, CV_32F);
  for (int v = 0; v < t.height; ++v)
    for (int u = 0; u < t.width; ++u) alt.at<float>(v, u) = float(t.gps.alt(v, u) / unit_m);
  dsm.bands = {alt};
  dsm.band_names = {unit_m == 1 ? "surface altitude (m)" : "surface altitude (" + unit + ")"};
  if (unit_m != 1 || t.crs != "EPSG:4326") dsm.unit = unit;  // EPSG:4326 sets keep their bytes
  dsm.nodata = std::nan("");
  io::write_geotiff((dir / "dsm.tif").string(), dsm);
  io::write_latlon_npz((dir / "tile_gps.npz").string(), t.gps);
  io::write_image((dir / "tile.png").string(), t.bgr);
}

// --tile-crs: "" (a lat/lon grid), "utm" (the scene's UTM zone, WGS 84) or any CRS PROJ knows.
std::string tile_crs_of(const std::string& option, const Location& where) {
  if (option != "utm") return option;
  const int zone = std::clamp(int(std::floor((where.lon_deg + 180) / 6)) + 1, 1, 60);
  return "EPSG:" + std::to_string((where.lat_deg >= 0 ? 32600 : 32700) + zone);
}

Eigen::Matrix3d intrinsics(int w, int h, double f, bool centre_half_pixel) {
  Eigen::Matrix3d K;
  const double cx = centre_half_pixel ? (w - 1) / 2.0 : w / 2.0, cy = centre_half_pixel ? (h - 1) / 2.0 : h / 2.0;
  K << f, 0, cx, 0, f, cy, 0, 0, 1;
  return K;
}

// The reference and the first drone view side by side, at the view's height (for a quick look).
void write_preview(const cv::Mat& reference, const cv::Mat& view, const fs::path& path) {
  cv::Mat ref;
  const double s = double(view.rows) / reference.rows;
  cv::resize(reference, ref, cv::Size(int(std::lround(reference.cols * s)), view.rows), 0, 0, cv::INTER_AREA);
  cv::Mat both(view.rows, ref.cols + 8 + view.cols, CV_8UC3, cv::Scalar(255, 255, 255));
  ref.copyTo(both(cv::Rect(0, 0, ref.cols, ref.rows)));
  view.copyTo(both(cv::Rect(ref.cols + 8, 0, view.cols, view.rows)));
  io::write_image(path.string(), both);
}

nlohmann::json camera_json(const camera::PinholeCamera& c, const geo::EarthModel& e) {
  const geo::Geodetic g = e.to_geodetic(c.center());
  std::vector<double> k(c.K.data(), c.K.data() + 9), m(c.cam2world.data(), c.cam2world.data() + 16);
  return {{"center_lat_deg", g.lat_deg}, {"center_lon_deg", g.lon_deg}, {"center_alt_m", g.alt_m},
          {"K_colmajor", k}, {"cam2world_colmajor", m}};
}
}  // namespace

SynthSummary run_synth(const SynthOptions& o) {
  const Preset preset = preset_by_name(o.preset);
  if (o.scenes < 1 || o.views < 1) fail("--scenes and --views must be at least 1");
  if (o.width < 16 || o.height < 16 || o.width > 8192 || o.height > 8192)
    fail("--size must be between 16x16 and 8192x8192, got " + std::to_string(o.width) + "x" + std::to_string(o.height));
  const bool sat_given = o.sat_width != 0 || o.sat_height != 0;
  const int sat_w = sat_given ? o.sat_width : o.width, sat_h = sat_given ? o.sat_height : o.height;
  if (sat_given && !preset.houses)
    fail("--sat-size is for the suburban preset's perspective satellite views (a tile's size is --tile-px)");
  if (sat_w < 16 || sat_h < 16 || sat_w > 8192 || sat_h > 8192)
    fail("--sat-size must be between 16x16 and 8192x8192, got " + std::to_string(sat_w) + "x" + std::to_string(sat_h));
  if (o.out.empty()) fail("--out is required");
  ensure_directory(o.out);
  const auto t0 = std::chrono::steady_clock::now();
  const bool suburban = preset.houses;
  const int tile_px = o.tile_px > 0 ? o.tile_px : int(std::lround(preset.tile_m / 1.0));
  SynthSummary summary;
  nlohmann::json manifest = {{"tool", "skyreg synth"}, {"preset", o.preset},     {"seed", o.seed},
                             {"earth", o.earth.name()}, {"size", {o.width, o.height}},
                             {"samples_per_pixel", o.spp_side * o.spp_side}, {"vehicles_move", o.vehicles_move}};
  if (sat_given) manifest["satellite_size"] = {sat_w, sat_h};  // absent: the drone views' size
  if (!o.satellite_sensor.ideal()) manifest["satellite_sensor"] = o.satellite_sensor.to_json();  // absent: ideal
  if (!o.tile_crs.empty()) {
    if (preset.houses) fail("--tile-crs is for the tile presets (urban, flat, demo); suburban references are perspective views");
    manifest["tile_crs"] = o.tile_crs;  // absent: EPSG:4326
  }
  if (!o.epoch_gap.none()) manifest["epoch_gap"] = o.epoch_gap.to_json();  // absent: none
  // The reference is capture 0, every drone view of a scene capture 1 (one drone campaign); a
  // reference at another epoch is capture 2, whose parked cars differ from the fixed world's too.
  auto satellite_light = [&](uint64_t seed) {
    Lighting l = satellite_lighting(seed, o.epoch_gap);
    l.shadows = o.shadows;
    if (!o.epoch_gap.none() && o.vehicles_move) l.capture = 2;
    return l;
  };
  auto drone_light = [&](uint64_t seed) {
    Lighting l = drone_lighting(seed);
    l.shadows = o.shadows;
    l.capture = o.vehicles_move ? 1 : 0;
    return l;
  };
  nlohmann::json scenes = nlohmann::json::array(), pairs = nlohmann::json::array();
  Progress progress("synth", size_t(o.scenes) * size_t(o.views + 1), o.progress);
  uint64_t rays = 0;
  for (int s = 0; s < o.scenes; ++s) {
    const uint64_t scene_seed = o.seed * 1000003ull + uint64_t(s);
    const Location& where = locations()[size_t(scene_seed % locations().size())];
    const World world(preset, scene_seed, where);
    const Renderer r(world, o.earth, o.threads);
    const std::string name = numbered_name("scene", s);
    const fs::path dir = fs::path(o.out) / name;
    // Hold out the last scene of every five as the test split (all when there is only one).
    const std::string split = (o.scenes == 1 || s % 5 == 4) ? "test" : "train";
    std::mt19937_64 rng(scene_seed * 7919 + 1);
    nlohmann::json sj = {{"name", name}, {"location", where.name}, {"split", split},
                         {"origin", {where.lat_deg, where.lon_deg, where.ground_alt_m}},
                         {"triangles", world.mesh().triangle_count()}};
    nlohmann::json refs = nlohmann::json::array();
    cv::Mat reference_image;
    if (!suburban) {
      ensure_directory((dir / "reference").string());
      ensure_directory((dir / "queries").string());
      OrthoTile tile = r.render_tile(tile_px, satellite_light(scene_seed), o.spp_side, tile_crs_of(o.tile_crs, where));
      tile.bgr = apply_satellite_sensor(tile.bgr, o.satellite_sensor, scene_seed);
      write_tile(tile, dir / "reference");
      reference_image = tile.bgr;
      refs.push_back(name + "/reference/tile.tif");
    } else {
      for (const char* d : {"GT_Images", "GT_NPZ", "GT_Sat_Images", "GT_Sat_NPZ"}) ensure_directory((dir / d).string());
      double alt = 0;
      const Pose p = satellite_pose(world, rng, alt);
      std::uniform_real_distribution<double> fov(10, 45);
      const double fov_v = fov(rng), f = (sat_h / 2.0) / std::tan(fov_v * M_PI / 360);
      const camera::PinholeCamera cam =
          r.camera_from_enu(p.center, p.cam_to_enu, intrinsics(sat_w, sat_h, f, false), sat_w, sat_h);
      RenderedView v = r.render(cam, satellite_light(scene_seed), o.spp_side);
      v.bgr = apply_satellite_sensor(v.bgr, o.satellite_sensor, scene_seed);
      io::FrameNpz fr;
      fr.depth = v.depth;
      fr.fov_vertical_deg = fov_v;
      fr.pos_ecef = cam.center();
      fr.rot_euler_xyz_deg = camera::euler_xyz_intrinsic_deg_from_rotation(cam.rotation());
      fr.earth = o.earth;  // the model its ECEF is on, stated
      io::write_frame_npz((dir / "GT_Sat_NPZ" / "sat_000.npz").string(), fr);
      io::write_image((dir / "GT_Sat_Images" / "sat_000.png").string(), v.bgr);
      reference_image = v.bgr;
      refs.push_back(name + "/GT_Sat_NPZ/sat_000.npz");
    }
    progress.advance(1, name + " reference");
    nlohmann::json queries = nlohmann::json::array();
    for (int q = 0; q < o.views; ++q) {
      std::uniform_real_distribution<double> fov_dist(40, 70);
      const double fov_v = fov_dist(rng);  // suburban only: the vertical field of view
      const Pose p = suburban ? suburban_drone_pose(world, r.scene(), rng, fov_v / 2 + 8)
                              : urban_drone_pose(world, r.scene(), rng);
      const std::string qn = numbered_name(suburban ? "drone" : "query", q);
      std::string npz_rel, png_rel;
      if (!suburban) {
        // A 1920-px-wide SkyReg frame has f = 1286.6 (73.5 deg horizontal FOV); keep that FOV at any size.
        const double f = o.width * 1286.56 / 1920.0;
        const camera::PinholeCamera cam =
            r.camera_from_enu(p.center, p.cam_to_enu, intrinsics(o.width, o.height, f, true), o.width, o.height);
        const RenderedView v = r.render(cam, drone_light(scene_seed * 31 + uint64_t(q)), o.spp_side);
        npz_rel = name + "/queries/" + qn + ".npz";
        png_rel = name + "/queries/" + qn + ".png";
        io::write_eval_npz((fs::path(o.out) / npz_rel).string(), io::EvalNpz::of_view(v.gps, cam, o.earth), true,
                           &v.depth);
        io::write_image((fs::path(o.out) / png_rel).string(), v.bgr);
        if (q == 0) write_preview(reference_image, v.bgr, dir / "preview.png");
        queries.push_back({{"name", qn}, {"image", png_rel}, {"npz", npz_rel}, {"camera", camera_json(cam, o.earth)}});
      } else {
        const double f = (o.height / 2.0) / std::tan(fov_v * M_PI / 360);
        const camera::PinholeCamera cam =
            r.camera_from_enu(p.center, p.cam_to_enu, intrinsics(o.width, o.height, f, false), o.width, o.height);
        const RenderedView v = r.render(cam, drone_light(scene_seed * 31 + uint64_t(q)), o.spp_side);
        io::FrameNpz fr;
        fr.depth = v.depth;
        fr.fov_vertical_deg = fov_v;
        fr.pos_ecef = cam.center();
        fr.rot_euler_xyz_deg = camera::euler_xyz_intrinsic_deg_from_rotation(cam.rotation());
        fr.earth = o.earth;  // the model its ECEF is on, stated
        npz_rel = name + "/GT_NPZ/" + qn + ".npz";
        png_rel = name + "/GT_Images/" + qn + ".png";
        io::write_frame_npz((fs::path(o.out) / npz_rel).string(), fr);
        io::write_image((fs::path(o.out) / png_rel).string(), v.bgr);
        if (q == 0) write_preview(reference_image, v.bgr, dir / "preview.png");
        queries.push_back({{"name", qn}, {"image", png_rel}, {"npz", npz_rel}, {"camera", camera_json(cam, o.earth)}});
      }
      pairs.push_back({{"query", npz_rel}, {"query_image", png_rel}, {"reference", refs[0]}, {"split", split}});
      ++summary.views;
      progress.advance(1, name + " " + qn);
    }
    sj["references"] = refs;
    sj["queries"] = queries;
    scenes.push_back(sj);
    rays += r.rays_cast();
    ++summary.scenes;
  }
  progress.finish();
  manifest["scenes"] = scenes;
  manifest["pairs"] = pairs;
  io::write_json((fs::path(o.out) / "manifest.json").string(), manifest);
  summary.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  summary.rays = rays;
  return summary;
}

}  // namespace skyreg::synth
