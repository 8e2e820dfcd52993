// skyreg register / skyreg bench: one drone image against a reference, or a whole synthetic or
// SkyReg-format benchmark with several methods and the paper's two tables.
#include <cstdio>
#include <tuple>
#include <cstring>
#include <sys/stat.h>
#include <unistd.h>
#include <exception>
#include <filesystem>
#include <functional>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <optional>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "commands.hpp"
#include "skyreg/camera/rotation.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/progress.hpp"
#include "skyreg/eval/dataset_eval.hpp"
#include "skyreg/eval/report.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/io/drone_metadata.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/pipeline/metadata_check.hpp"
#include "skyreg/pipeline/outputs.hpp"
#include "skyreg/pipeline/register.hpp"
#include "skyreg/recon/tile_reference.hpp"

namespace fs = std::filesystem;

namespace skyreg::app {

namespace {
struct RegisterCli {
  std::string query, reference, dem, ref_npz, query_npz, out, earth = "sphere", weights, device = "cpu";
  std::string prior, focal, heading, dem_unit;
  std::optional<double> ground_alt;
  int max_ref_side = recon::TileOptions{}.max_side;
  pipeline::RegisterOptions o;
  std::string settings;  // every option as CLI11 prints a configuration (a folder run records it)
  bool quiet = false;    // a folder run: no progress bar
};

double parse_number(const std::string& text, const std::string& option) {
  char* end = nullptr;
  const double x = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || !std::isfinite(x)) fail(option + " must be a number or exif, got '" + text + "'");
  return x;
}

// --prior exif[,RADIUS_M]: the photo's own GPS picks the window.
bool is_exif_prior(const std::string& prior) { return prior == "exif" || prior.rfind("exif,", 0) == 0; }

// --prior, --focal and --heading: values, or "exif" for the query photo's own metadata (`meta`, or
// the error that reading it gave). Where the priors came from goes into summary.json.
void resolve_priors(RegisterCli& c, const cv::Mat& query, const std::optional<io::DroneMetadata>& meta,
                    const std::exception_ptr& meta_error, std::optional<recon::GeoWindow>& window,
                    nlohmann::json& priors, bool unturned) {
  const auto metadata = [&]() -> const io::DroneMetadata& {
    if (!meta) std::rethrow_exception(meta_error);
    return *meta;
  };
  if (!c.prior.empty()) {
    if (is_exif_prior(c.prior)) {
      const io::DroneMetadata& m = metadata();
      if (!m.lat_deg) fail(c.query, "--prior exif: the photo has no GPS position in its EXIF or XMP" + m.problems_text());
      recon::GeoWindow w{*m.lat_deg, *m.lon_deg};
      std::string radius_from = "default";
      if (c.prior != "exif") {
        w.radius_m = recon::parse_geo_window("0,0," + c.prior.substr(5), "--prior exif,RADIUS_M").radius_m;
        radius_from = "--prior";
      } else if (m.relative_alt_m && *m.relative_alt_m > 0 && m.gimbal_pitch_deg) {
        // An oblique view sees further than the default radius: as far as its top edge reaches, from
        // the height above take-off (about the ground's) and the gimbal's pitch (the vertical field
        // of view from the photo's focal, else 60 degrees). Up to 1500 m, for views near the horizon.
        const auto f = m.focal_px(query.cols, query.rows);
        const int rows_as_taken = unturned ? query.cols : query.rows;
        const double half_fov = f ? std::atan(rows_as_taken / (2 * *f)) : 30 * M_PI / 180;
        const double top = std::abs(*m.gimbal_pitch_deg) * M_PI / 180 - half_fov;  // below the horizon
        const double reach = top > 0.05 ? *m.relative_alt_m / std::tan(top) : 1e9;
        if (1.25 * reach > w.radius_m) {
          w.radius_m = std::min(1500.0, 1.25 * reach);
          char b[160];
          std::snprintf(b, sizeof b, "the view's reach: %.0f m above take-off, pitch %.0f deg", *m.relative_alt_m,
                        *m.gimbal_pitch_deg);
          radius_from = b;
        }
      }
      window = w;
      priors["position"] = {{"lat_deg", w.lat_deg}, {"lon_deg", w.lon_deg}, {"radius_m", w.radius_m},
                            {"from", m.position_from}, {"radius_from", radius_from}};
    } else {
      window = recon::parse_geo_window(c.prior);
      priors["position"] = {{"lat_deg", window->lat_deg}, {"lon_deg", window->lon_deg},
                            {"radius_m", window->radius_m}, {"from", "--prior"}};
    }
  }
  if (!c.focal.empty()) {
    if (c.focal == "exif") {
      std::string how;
      const io::DroneMetadata& m = metadata();
      const auto f = m.focal_px(query.cols, query.rows, &how);
      if (!f && m.focal_mm)
        fail(c.query, "--focal exif: the photo's EXIF has its focal length (" + std::to_string(*m.focal_mm).substr(0, 5) +
                          " mm) but no sensor size to make it pixels (FocalPlaneXResolution) and no 35 mm "
                          "equivalent; give --focal PX" + m.problems_text());
      if (!f)
        fail(c.query, "--focal exif: the photo's EXIF/XMP has no focal length (FocalLength, 35 mm equivalent)" +
                          m.problems_text());
      c.o.match.focal_prior_px = *f;
      priors["focal"] = {{"px", *f}, {"from", how}};
    } else {
      c.o.match.focal_prior_px = parse_number(c.focal, "--focal");
      if (!(c.o.match.focal_prior_px > 0)) fail("--focal must be a focal length in pixels over 0, got '" + c.focal + "'");
      priors["focal"] = {{"px", c.o.match.focal_prior_px}, {"from", "--focal"}};
    }
  }
  if (!c.heading.empty()) {
    if (c.heading == "exif") {
      const io::DroneMetadata& m = metadata();
      const auto h = m.heading_deg();
      if (!h)
        fail(c.query, "--heading exif: the photo's XMP has no gimbal or aircraft yaw (nor EXIF GPSImgDirection)" +
                          m.problems_text());
      if (!unturned && m.turned_against_exif_size(query.cols, query.rows))
        fail(c.query, "--heading exif: the photo is " + std::to_string(query.cols) + "x" + std::to_string(query.rows) +
                          " but its EXIF size is " + std::to_string(m.exif_width) + "x" + std::to_string(m.exif_height) +
                          ": it was turned after it was taken, so the camera's yaw is not its heading; give "
                          "--heading DEG for the photo as it is, or none");
      c.o.match.heading_prior_deg = *h;
      priors["heading"] = {{"deg", *h}, {"from", m.orientation_from}};
    } else {
      c.o.match.heading_prior_deg = parse_number(c.heading, "--heading");
      priors["heading"] = {{"deg", c.o.match.heading_prior_deg}, {"from", "--heading"}};
    }
  }
}

// Whether a registration's camera has its image upside down. By
// gravity where the view is tilted (the image's down axis points down, or up when it is upside
// down); for a view near straight down, by the photo's yaw (`by` says which: "gravity", "yaw", or
// "" when neither can tell, and it is then taken as found).
bool upside_down(const pipeline::CameraInEnu& camera, const io::DroneMetadata& m, std::string& by) {
  const Eigen::Vector3d& down = camera.down;
  if (std::abs(down.z()) > std::sin(15 * M_PI / 180)) {
    by = "gravity";
    return down.z() > 0;
  }
  if (const auto yaw = m.heading_deg(); yaw && std::hypot(down.x(), down.y()) > 0.5) {
    by = "yaw";
    const double top = std::atan2(-down.x(), -down.y()) * 180 / M_PI;
    return std::abs(std::remainder(top - *yaw, 360.0)) > 90;
  }
  by.clear();
  return false;
}

// A map turned as cv::rotate turns an image (`code`: cv::ROTATE_90_CLOCKWISE, ...).
template <class T>
Raster<T> rotated(const Raster<T>& r, int code) {
  if (r.empty()) return r;
  const cv::Mat in(r.rows, r.cols, cv::DataType<T>::type, const_cast<T*>(r.data.data()));
  cv::Mat out;
  cv::rotate(in, out, code);
  Raster<T> t(out.rows, out.cols);
  std::memcpy(t.data.data(), out.data, t.size() * sizeof(T));
  return t;
}
io::LatLonMap rotated(const io::LatLonMap& m, int code) {
  io::LatLonMap t;
  t.lat = rotated(m.lat, code);
  t.lon = rotated(m.lon, code);
  t.alt = rotated(m.alt, code);
  t.valid = rotated(m.valid, code);
  return t;
}

recon::GeoReference load_reference(const RegisterCli& c, const std::optional<recon::GeoWindow>& window,
                                   const geo::EarthModel& earth) {
  if (!c.ref_npz.empty()) {
    if (!c.dem.empty() || c.ground_alt || window)
      fail("--dem, --ground-alt and --prior are for orthographic tiles; a perspective reference (--ref-npz) has its depth");
    return recon::load_frame_reference(c.reference, c.ref_npz, earth);
  }
  recon::TileOptions t;
  t.tile = c.reference;
  t.dsm = c.dem;
  t.ground_alt_m = c.ground_alt;
  t.dsm_unit = c.dem_unit;
  t.window = window;
  if (c.max_ref_side != 0 && c.max_ref_side < 64)
    fail("--max-ref-side must be 0 (native resolution) or at least 64 px, got " + std::to_string(c.max_ref_side));
  t.max_side = c.max_ref_side;
  return recon::load_tile_reference(t, earth);
}

// What register says about a reference as it was read (a window, a coarser read, guessed bands or
// units, tile pixels without a height).
void note_reference(const RegisterCli& c, const recon::GeoReference& ref) {
  if (ref.tile_read && (ref.tile_read->windowed() || ref.tile_read->scale != 1))
    std::fprintf(stderr, "reference: %dx%d px of %s's %dx%d%s\n", ref.width(), ref.height(), c.reference.c_str(),
                 ref.tile_read->file_width, ref.tile_read->file_height,
                 ref.tile_read->scale != 1 ? (", read at 1/" + std::to_string(ref.tile_read->scale).substr(0, 4) +
                                              " resolution (--max-ref-side)").c_str()
                                           : "");
  if (ref.tile_read && ref.tile_read->colour_bands > 3 && ref.tile_read->rgb_from == "first three")
    std::fprintf(stderr, "reference: %s has %d bands and says not which are red, green and blue (no colour "
                         "interpretation or band names): bands 1-3 are taken as such\n",
                 c.reference.c_str(), ref.tile_read->colour_bands);
  if (ref.surface.unit_from.rfind("assumed like", 0) == 0)  // feet taken for heights: worth a line
    std::fprintf(stderr, "reference: %s declares no height unit; its heights are taken in %s, like its axes "
                         "(--dem-unit says otherwise)\n", ref.surface.path.c_str(), ref.surface.unit.c_str());
  if (ref.transparent_pixels > 0)
    std::fprintf(stderr, "reference: %zu pixels of %s are transparent (alpha 0) where its depth has values: left "
                         "invalid\n", ref.transparent_pixels, c.reference.c_str());
  if (ref.surface.uncovered_pixels > 0)
    std::fprintf(stderr, "reference: %zu tile pixels have no height in %s (left invalid)\n", ref.surface.uncovered_pixels,
                 ref.surface.path.c_str());
}

// The options every photo shares, checked once: a bad one is one `skyreg: error:` line (not CLI11's).
void prepare_options(RegisterCli& c) {
  pipeline::check_options(c.o);
  c.o.backbone = pipeline::backbone_spec(c.o.backbone, c.weights, c.device);
  if (::isatty(2))  // at a terminal: what a long pnp-dem search is doing (logs and pipes stay clean)
    c.o.match.on_stage = [](const std::string& stage) { std::fprintf(stderr, "pnp-dem: %s\n", stage.c_str()); };
  if (c.ref_npz.empty() && c.dem.empty() && !c.ground_alt && pipeline::needs_heights(c.o.method))
    fail(c.o.method + " needs the reference's heights: give --dem DSM.tif, or --ground-alt H for flat ground at H "
                      "metres (homography and center need none)");
}

// Which file a photo is, for a folder run's resume (summary.json query_file): its size and a hash of
// all of it.
nlohmann::json photo_file(const std::string& path) {
  std::error_code ec;
  const uint64_t bytes = fs::file_size(path, ec);
  if (ec) fail(path, "cannot read: " + ec.message());
  return {{"bytes", bytes}, {"fnv1a", file_fnv1a(path)}};
}

// One photo into c.out: its outputs written, the registration's summary returned. A registration that
// fails (or a photo that cannot be used) throws skyreg::Error saying why, its summary.json written
// where there was one. `shared`: the reference a folder's photos share (null: read for this photo).
nlohmann::json register_photo(RegisterCli c, const geo::EarthModel& earth, const match::PreparedReference* shared) {
  cv::Mat opaque;  // an alpha band's (undistorted photos' transparent borders): its pixels left out
  const cv::Mat q = io::read_image_bgr(c.query, &opaque);
  // The photo's metadata, read once. Unreadable, it matters only to the exif options, which say why.
  std::optional<io::DroneMetadata> meta;
  std::exception_ptr meta_error;
  try {
    meta = io::read_drone_metadata(c.query);
  } catch (const Error&) {
    meta_error = std::current_exception();
  }
  // Viewers turn a photo by its EXIF Orientation; skyreg registers the pixels as stored (the frame its
  // EXIF/XMP describe), so the outputs are on that grid: said, so that nobody lines them up turned.
  const int orientation = meta ? meta->orientation : 1;
  if (orientation != 1)
    std::fprintf(stderr, "query: EXIF Orientation %d (viewers show it turned); registered as stored, the outputs "
                         "are on its stored pixel grid (%dx%d)\n", orientation, q.cols, q.rows);
  // Turned a quarter after it was taken (its pixels against its EXIF size: a portrait copy of a
  // landscape photo): registered as taken, turned back, for the matching and the camera search
  // expect a camera without roll, and its yaw is the heading of the photo as taken. Which way it was
  // turned no tag says: both are tried. The outputs are on its pixels as stored.
  const bool unturn = meta && meta->turned_against_exif_size(q.cols, q.rows) && !meta->rolled_on_side() &&
                      c.query_npz.empty() && c.o.pointmaps.empty();
  std::optional<recon::GeoWindow> window;
  nlohmann::json priors = nlohmann::json::object();
  resolve_priors(c, q, meta, meta_error, window, priors, unturn);
  {  // priors the method does not use: said, so that a result is not read as one that used them
    const std::string& m = c.o.method;
    const bool pnp = m == "pnp-dem" || m == "mast3r-pnp", pointmaps = m == "pointmap" || m == "pointmap-anchored";
    if (priors.contains("focal") && !pnp)
      std::fprintf(stderr, "note: --focal is for pnp-dem and mast3r-pnp; %s does not use it\n", m.c_str());
    if (priors.contains("heading") && (pointmaps || m == "center"))
      std::fprintf(stderr, "note: --heading is for the matching methods; %s does not use it\n", m.c_str());
  }
  pipeline::check_options(c.o);
  std::optional<recon::GeoReference> own;  // this photo's reference, when it shares none
  if (!shared) own = [&] {
    try {
      return load_reference(c, window, earth);
    } catch (const Error& e) {  // a prior from the photo's metadata: say so, it is not one the user typed
      const std::string m = e.what();
      if (priors.contains("position") && priors["position"].value("from", "") != "--prior" &&
          m.find("is outside the tile") != std::string::npos)
        throw Error(m + "; the prior is the photo's own GPS (" + priors["position"].value("from", "") +
                    "), so the photo was taken elsewhere or the tile is of another place");
      throw;
    }
  }();
  if (own) note_reference(c, *own);
  const recon::GeoReference& ref = own ? *own : shared->reference();
  pipeline::prepare_output_folder(c.out);  // a bad --out said now, not after the registration
  io::LatLonMap truth;
  std::optional<camera::PinholeCamera> truth_camera;
  if (!c.query_npz.empty()) {
    const std::optional<geo::EarthModel> on = io::declared_earth(io::NpzReader(c.query_npz), c.query_npz);
    if (on && on->is_sphere() != earth.is_sphere())
      fail(c.query_npz, "stores its lat/lon on " + on->name() + "; --earth " + earth.name() +
                            " would mix Earth models (give --earth " + on->name() + ")");
    truth = io::read_ground_truth_npz(c.query_npz, earth, /*with_alt=*/true, &truth_camera);
  }
  const io::LatLonMap* gt = c.query_npz.empty() ? nullptr : &truth;
  const camera::PinholeCamera* gt_camera = truth_camera ? &*truth_camera : nullptr;
  // A turned photo's tries share one --budget-s: each gets what the ones before it left.
  const auto started = std::chrono::steady_clock::now();
  const auto spent_s = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count(); };
  double tries_s = 0;  // the registrations' own total_s, summed over the tries
  // `shown`: the image's alpha (empty: none), on its grid: transparent pixels are left out of the
  // lat/lon before a camera is fitted to them.
  const auto registration = [&](const cv::Mat& image, const cv::Mat& shown) {
    pipeline::RegisterOptions o = c.o;
    if (o.match.budget_s > 0) {
      const double left = c.o.match.budget_s - spent_s();
      if (left <= 0) {
        pipeline::RegisterResult none;
        none.failure = "no time left of --budget-s " + std::to_string(int(std::lround(c.o.match.budget_s))) + " s";
        return none;
      }
      o.match.budget_s = left;
    }
    pipeline::RegisterResult t = shared ? pipeline::register_query(image, *shared, gt, o, gt_camera)
                                        : pipeline::register_query(image, ref, gt, o, gt_camera);
    pipeline::leave_out_transparent(t, shown, earth);
    tries_s += t.summary.contains("timings") ? t.summary["timings"].value("total_s", 0.0) : 0.0;
    return t;
  };
  pipeline::RegisterResult r;
  cv::Size as_taken = q.size();  // the image the camera found is of
  std::string direction_by;      // how a turned photo's direction was told
  if (!unturn) {
    r = registration(q, opaque);
  } else {
    bool first = true;  // its result is kept even when it fails (the second's only when it works)
    for (const auto& [undo, redo, name] : {std::tuple{cv::ROTATE_90_COUNTERCLOCKWISE, cv::ROTATE_90_CLOCKWISE, "counter-clockwise"},
                                           std::tuple{cv::ROTATE_90_CLOCKWISE, cv::ROTATE_90_COUNTERCLOCKWISE, "clockwise"}}) {
      cv::Mat taken, taken_shown;
      cv::rotate(q, taken, undo);
      if (!opaque.empty()) cv::rotate(opaque, taken_shown, undo);
      pipeline::RegisterResult t = registration(taken, taken_shown);
      if (t.ok || first) {
        r = std::move(t);
        as_taken = taken.size();
        if (r.ok) r.latlon = rotated(r.latlon, redo);
        // The camera search takes a view upside down too (the lat/lon are the same): a camera found
        // upside down (by gravity, or the yaw near straight down) was turned the other way. Its pose
        // is then turned half a turn about its axis, to be the photo's as taken.
        std::string way = name;
        const std::optional<pipeline::CameraInEnu> camera = r.ok ? pipeline::camera_in_enu(r.summary, earth) : std::nullopt;
        if (camera && upside_down(*camera, *meta, direction_by)) {
          std::vector<double> pose = r.summary["cam2world_colmajor"].get<std::vector<double>>();
          for (int k = 0; k < 8; ++k) pose[size_t(k)] = -pose[size_t(k)];  // x and y axes
          r.summary["cam2world_colmajor"] = pose;
          way = std::string(name) == "clockwise" ? "counter-clockwise" : "clockwise";
        }
        char b[320];
        std::snprintf(b, sizeof b, "the photo is %dx%d and its EXIF size %dx%d (turned after it was taken): registered "
                                   "turned back, as taken (90 deg %s); its camera (focal_px, cam2world_colmajor) is of "
                                   "that image", q.cols, q.rows, meta->exif_width, meta->exif_height, way.c_str());
        r.summary["registered_unturned"] = b;
        r.summary["registered_unturned_deg"] = way == "clockwise" ? 90 : -90;  // the stored pixels turned so
        r.summary["registered_unturned_from"] = direction_by.empty() ? "the search (neither gravity nor a yaw tells)"
                                                                     : direction_by;
      } else {
        r.failure += "; turned back the other way: " + t.failure;
      }
      first = false;
      if (r.ok) break;
    }
    if (!r.ok) {  // not turned after all (a portrait crop that kept the EXIF size, say): as stored
      pipeline::RegisterResult stored = registration(q, opaque);
      if (stored.ok) {
        r = std::move(stored);
        as_taken = q.size();
        r.summary["registered_unturned"] = "tried turned back either way (its EXIF size says it was turned), "
                                           "which failed; registered as stored";
      } else {
        r.failure += "; as stored: " + stored.failure;
        for (const char* k : {"registered_unturned", "registered_unturned_deg", "registered_unturned_from"}) r.summary.erase(k);
      }
    }
    // The photo's time is every try's (the index's seconds, bench's per-query times), the kept one's
    // stays in timings.this_try_s.
    if (r.summary.contains("timings") && r.summary["timings"].is_object()) {
      r.summary["timings"]["this_try_s"] = r.summary["timings"].value("total_s", 0.0);
      r.summary["timings"]["total_s"] = tries_s;
    }
  }
  if (r.summary.contains("query_transparent_pixels"))
    std::fprintf(stderr, "query: %zu pixels are transparent (alpha 0): left out of the lat/lon and the mosaic\n",
                 r.summary["query_transparent_pixels"].get<size_t>());
  if (!priors.empty()) r.summary["priors"] = priors;
  if (orientation != 1) r.summary["query_exif_orientation"] = orientation;
  r.summary["query_file"] = photo_file(c.query);
  std::string failed = "registration failed (" + c.o.method + "): " + r.failure;
  if (unturn && !r.ok) failed += " (tried turned back either way, as its EXIF size says it was turned after it was taken, and as stored)";
  // Priors narrow the search to cameras they allow: a wrong one (a yaw that is not these pixels'
  // heading, a resized photo's focal) hides the right camera, so a failure names them.
  if (!r.ok && (priors.contains("heading") || priors.contains("focal"))) {
    std::string which;
    for (const char* k : {"heading", "focal"})
      if (priors.contains(k))
        which += std::string(which.empty() ? "" : " and ") + "--" + k + " " +
                 std::to_string(int(std::lround(priors[k].value(std::string(k) == "heading" ? "deg" : "px", 0.0)))) +
                 (std::string(k) == "heading" ? " deg" : " px") +
                 (priors[k].value("from", std::string()).rfind("--", 0) == 0 ? "" : " (" + priors[k].value("from", std::string()) + ")");
    failed += "; the search kept to cameras that " + which + " allow" + (which.find(" and ") == std::string::npos ? "s" : "") +
              ": if that is not this photo's, try without it";
  }
  // The point-map methods and homography take the lat/lon their maps give, found by no camera; a camera
  // that explains them is the sign they are a view of this place. A network that does not fit the
  // pair, or a homography of matches that agree by chance, gives lat/lon no camera explains (on four
  // fresh synthetic sets the 11 homographies no camera explained were 5.5-317 m off, the 34 others
  // 0.3-33 m). Said in summary.json `unverified`, on stderr and in a folder run's index.
  const bool camera_free = c.o.method == "pointmap" || c.o.method == "pointmap-anchored" || c.o.method == "homography";
  if (r.ok && camera_free && r.summary.contains("camera_fit")) {
    const nlohmann::json& f = r.summary["camera_fit"];
    const double rms = f.value("reprojection_px", 0.0), diag = std::hypot(double(q.cols), double(q.rows));
    if (f.contains("failure") || rms > 0.02 * diag)
      r.summary["unverified"] =
          f.contains("failure")
              ? std::string("no pinhole camera explains them: ") +
                    (c.o.method == "homography" ? "a homography of matches that agree by chance?"
                                                : "are the point maps a view of this place?")
              : "a camera explains them only to " + std::to_string(int(rms)) + " px";
  }
  if (r.ok && meta) {  // the camera found against the photo's own GPS, focal and yaw
    std::string disagreement;
    io::DroneMetadata against = *meta;
    if (direction_by == "yaw") {  // it decided the direction, so it checks nothing: left out
      against.gimbal_yaw_deg.reset();
      against.flight_yaw_deg.reset();
      against.gps_img_direction_deg.reset();
    }
    const nlohmann::json check =
        pipeline::check_against_metadata(r.summary, against, as_taken.width, as_taken.height, earth, disagreement);
    if (!check.empty()) r.summary["metadata_check"] = check;
    if (!disagreement.empty() && !r.summary.contains("unverified"))
      r.summary["unverified"] = "the camera found disagrees with the photo's metadata: " + disagreement;
  }
  try {
    pipeline::write_outputs(r, q, ref, c.out);
  } catch (const Error& e) {
    if (!r.ok) fail(c.query, failed + "; and its summary.json was not written: " + e.what());
    throw;
  }
  if (!r.ok) fail(c.query, failed + "; see " + c.out + "/summary.json");
  if (r.summary.contains("unverified"))
    std::fprintf(stderr, "warning: %s: the registered lat/lon are unverified (%s)\n", c.query.c_str(),
                 r.summary["unverified"].get<std::string>().c_str());
  std::printf("%s: %s, %zu pixels registered, median GPS %.7f %.7f -> %s/\n", c.query.c_str(), c.o.method.c_str(),
              size_t(r.summary["valid_pixels"]), double(r.summary["median_gps"]["lat_deg"]),
              double(r.summary["median_gps"]["lon_deg"]), c.out.c_str());
  return r.summary;
}

// --query FOLDER: its photos, as paths relative to it (sorted), in its subfolders too (symlinked ones
// followed, each folder once), each named by its own path (a link by the link's). Left out, and
// counted by kind in `left_out`: other files (a flight folder holds videos, subtitles with telemetry,
// raw DNGs), hidden ones (macOS's ._ copies, thumbnail folders), --out and any earlier folder run's
// outputs (a folder holding a register.json), folders and links that cannot be read.
std::vector<fs::path> list_photos(const RegisterCli& c, std::string& left_out) {
  std::vector<fs::path> photos;
  std::map<std::string, int> skipped;
  const fs::path out = fs::weakly_canonical(c.out);
  if (fs::weakly_canonical(c.query) == out)
    fail("--out " + c.out + " is the --query folder: give the outputs a folder of their own");
  std::vector<fs::path> seen;  // canonical folders walked: a link back up is walked once
  const std::function<void(const fs::path&, const fs::path&)> walk = [&](const fs::path& dir, const fs::path& rel) {
    std::error_code ec;
    const fs::path canonical = fs::canonical(dir, ec);
    if (ec) return void(++skipped["unreadable folders"]);
    if (std::find(seen.begin(), seen.end(), canonical) != seen.end()) return void(++skipped["folders seen already (links)"]);
    seen.push_back(canonical);
    std::vector<fs::directory_entry> entries;
    for (auto it = fs::directory_iterator(dir, ec); !ec && it != fs::directory_iterator(); it.increment(ec))
      entries.push_back(*it);
    if (ec) return void(++skipped["unreadable folders"]);
    // In name order, real folders before links: a folder and a link to it name its photos the same
    // way on every copy of the tree (by the folder), whatever order the file system lists them in.
    std::sort(entries.begin(), entries.end(), [](const fs::directory_entry& a, const fs::directory_entry& b) {
      std::error_code x, y;
      const bool la = a.is_symlink(x), lb = b.is_symlink(y);
      return la != lb ? lb : a.path().filename() < b.path().filename();
    });
    for (const fs::directory_entry& e : entries) {
      const std::string name = e.path().filename().string();
      if (name.empty() || name[0] == '.') {
        ++skipped["hidden"];
        continue;
      }
      std::error_code st;
      const fs::file_status status = e.status(st);  // through links
      if (st) {
        ++skipped["unreadable links"];
        continue;
      }
      if (fs::is_directory(status)) {
        std::error_code q;
        if (fs::weakly_canonical(e.path(), q) == out) continue;
        if (fs::exists(e.path() / "register.json", q)) {
          ++skipped["earlier outputs"];
          continue;
        }
        walk(e.path(), rel / name);
        continue;
      }
      if (!fs::is_regular_file(status)) continue;
      if (io::is_image_path(name)) {
        photos.push_back(rel / name);
      } else {
        const std::string ext = lower_extension(name);
        ++skipped[ext.empty() ? "(no extension)" : ext];
      }
    }
  };
  walk(c.query, fs::path());
  std::sort(photos.begin(), photos.end());
  for (const auto& [kind, n] : skipped) left_out += (left_out.empty() ? "" : ", ") + std::to_string(n) + " " + kind;
  if (photos.empty())
    fail(c.query, "holds no photos (.jpg, .jpeg, .png, .tif or .tiff, in it or its subfolders)" +
                      (left_out.empty() ? std::string() : "; left out: " + left_out));
  // Each photo's outputs go to --out/<its path without the extension>/: two photos must not share one.
  std::map<fs::path, fs::path> folder_of;
  for (const char* own : {"index.csv", "footprints.geojson", "mosaic.vrt", "register.json"})
    folder_of.emplace(own, std::string("the run's own ") + own);
  for (const fs::path& p : photos) {
    const fs::path f = fs::path(p).replace_extension();
    if (const auto own = folder_of.find(*f.begin()); own != folder_of.end() && std::distance(f.begin(), f.end()) > 1)
      fail(c.query, "holds " + p.string() + ", whose outputs would go into a folder named like " + own->second.string() +
                        ": give it another name");
    if (const auto [it, fresh] = folder_of.emplace(f, p); !fresh)
      fail(c.query, "holds " + it->second.string() + " and " + p.string() + ", whose outputs would share " +
                        (fs::path(c.out) / f).string() + "/: give them other names or register them apart");
  }
  return photos;
}

// A value as CLI11 prints it ('"0.80"', '[1, 1.41421, 2]'), written one way: numbers (lists of them
// too) by their value, text without its quotes.
std::string normalised_value(std::string v) {
  const auto strip = [&](char open, char close) {
    if (v.size() >= 2 && v.front() == open && v.back() == close) v = v.substr(1, v.size() - 2);
  };
  strip('"', '"');
  strip('\'', '\'');
  strip('[', ']');
  std::string numbers;
  std::stringstream ss(v);
  for (std::string token; std::getline(ss, token, ',');) {
    token.erase(0, token.find_first_not_of(" \t"));
    token.erase(token.find_last_not_of(" \t") + 1);
    char* end = nullptr;
    const double x = std::strtod(token.c_str(), &end);
    if (token.empty() || *end != '\0') return v;
    char b[40];
    std::snprintf(b, sizeof b, "%.15g", x);
    numbers += (numbers.empty() ? "" : ",") + std::string(b);
  }
  return numbers;
}

// The options of a folder run as lines "name=value" (--out aside; files by their full paths), to
// compare a rerun's: a rerun from another folder, or with a default written out, is the same run.
std::vector<std::string> folder_settings(const RegisterCli& c) {
  std::vector<std::string> lines;
  std::stringstream ss(c.settings);
  for (std::string line; std::getline(ss, line);) {
    const size_t eq = line.find('=');
    if (eq == std::string::npos) continue;
    std::string name = line.substr(0, eq);
    name.erase(name.find_last_not_of(' ') + 1);
    if (name == "out" || name == "quiet") continue;  // where the outputs go and what is shown, not what they hold
    std::string value = normalised_value(line.substr(line.find_first_not_of(' ', eq + 1) == std::string::npos
                                                         ? line.size() : line.find_first_not_of(' ', eq + 1)));
    for (const auto& [file_option, path] : {std::pair<std::string, const std::string*>{"query", &c.query},
                                            {"reference", &c.reference}, {"dem", &c.dem}, {"ref-npz", &c.ref_npz},
                                            {"weights", &c.weights}})
      if (name == file_option && !path->empty()) value = fs::weakly_canonical(*path).string();
    lines.push_back(name + "=" + value);
  }
  std::sort(lines.begin(), lines.end());
  return lines;
}

std::string csv_field(const std::string& s) {  // RFC 4180: quoted, with its quotes doubled, where needed
  if (s.find_first_of(",\"\r\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char ch : s) q += ch == '"' ? std::string("\"\"") : std::string(1, ch);
  return q + "\"";
}

// Whether a folder run's --out holds any photo's registration (a summary.json that says ok).
bool holds_a_registration(const fs::path& out) {
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(out, ec); !ec && it != fs::recursive_directory_iterator();
       it.increment(ec)) {
    if (it->path().filename() != "summary.json") continue;
    try {
      if (io::read_json(it->path().string()).value("ok", false)) return true;
    } catch (const std::exception&) {
    }
  }
  return false;
}

// skyreg register --query FOLDER: every photo in it into --out/NAME/, against one reference (read
// once, with what matching derives from it, unless each photo's own GPS picks its window). A photo
// that fails is recorded and the run goes on; a rerun of the same command registers only what is not
// registered yet. --out gets index.csv (one line per photo), footprints.geojson (every registered
// photo's outline, one layer), mosaic.vrt (their mosaics as one raster, later photos on top) and
// register.json (the options, for the rerun's check).
int run_register_folder(RegisterCli c) {
  if (!c.query_npz.empty()) fail("--query-npz is the ground truth of one photo; a --query folder takes none");
  if (!c.o.pointmaps.empty()) fail("--pointmaps are one pair's; a --query folder takes none");
  const std::string method = c.o.method;
  if (pipeline::uses_backbone(method) && (c.o.backbone.rfind("oracle", 0) == 0 || c.o.backbone.rfind("noisy", 0) == 0))
    fail("--backbone " + c.o.backbone + " makes its point maps from each photo's ground truth (--query-npz), which a "
         "--query folder has none of: give --backbone mast3r --weights W, or another method");
  prepare_options(c);
  const geo::EarthModel earth = geo::EarthModel::parse(c.earth);
  std::string left_out;
  const std::vector<fs::path> photos = list_photos(c, left_out);
  const fs::path out(c.out);
  const fs::path record = out / "register.json";
  const std::vector<std::string> settings = folder_settings(c);
  // A photo an earlier run of these options registered, and that has not changed since: its
  // summary, kept.
  const auto registered_before = [&](const fs::path& photo) -> std::optional<nlohmann::json> {
    const fs::path done = out / fs::path(photo).replace_extension() / "summary.json";
    std::error_code ec;
    if (!fs::exists(done, ec)) return std::nullopt;
    nlohmann::json summary;
    try {
      summary = io::read_json(done.string());
      if (!summary.value("ok", false)) return std::nullopt;
    } catch (const std::exception&) {  // unreadable, or not a summary: done again
      return std::nullopt;
    }
    // The same file: by its size and bytes, for a photo replaced by another keeps or even moves back
    // its modification time (`cp -p`, a card copied again), and one only touched has not changed.
    // Summaries from before query_file: by modification time.
    const std::string path = (fs::path(c.query) / photo).string();
    if (summary.contains("query_file")) {
      try {
        if (summary["query_file"] != photo_file(path)) return std::nullopt;
      } catch (const std::exception&) {
        return std::nullopt;
      }
      return summary;
    }
    std::error_code taken, written;
    const auto photo_time = fs::last_write_time(path, taken);
    const auto summary_time = fs::last_write_time(done, written);
    if (taken || written || photo_time > summary_time) return std::nullopt;
    return summary;
  };
  bool resuming = false;
  {
    std::error_code ec;
    if (fs::exists(out, ec) && !fs::is_directory(out, ec)) fail(c.out, "--out exists and is not a folder");
    if (fs::exists(record, ec)) {
      std::vector<std::string> before;
      try {
        before = io::read_json(record.string()).at("options").get<std::vector<std::string>>();
      } catch (const std::exception& e) {
        fail(record.string(), std::string("is not the register.json of a folder run (") + e.what() +
                                  "): give another --out, or remove it");
      }
      std::vector<std::string> changed;
      for (const std::string& line : settings)
        if (!std::binary_search(before.begin(), before.end(), line)) changed.push_back(line);
      for (const std::string& line : before)
        if (!std::binary_search(settings.begin(), settings.end(), line)) changed.push_back("was " + line);
      // Other options are refused only where they would mix with photos registered before (an earlier
      // run that registered none, a misspelt --reference say, is simply done again).
      if (!changed.empty() && holds_a_registration(out)) {
        std::string what;
        for (const std::string& l : changed) what += (what.empty() ? "" : "; ") + l;
        fail(c.out, "holds a folder run with other options (" + what +
                        "): its photos would mix two registrations; give another --out, or remove it");
      }
      resuming = changed.empty();
    } else if (fs::is_directory(out, ec) && !fs::is_empty(out, ec)) {
      fail(c.out, "--out holds files but no register.json of a folder run: give an empty or new folder");
    }
    fs::create_directories(out);
    io::write_json(record.string(), {{"options", settings}});
  }
  if (!left_out.empty())
    std::fprintf(stderr, "register: %zu photos in %s; left out: %s\n", photos.size(), c.query.c_str(), left_out.c_str());
  // One reference for all, unless each photo's GPS is its prior (then each reads its own window).
  const bool own_windows = is_exif_prior(c.prior);
  // Read when a photo first needs it (a rerun with every photo registered reads none).
  std::optional<recon::GeoReference> ref;
  std::unique_ptr<match::PreparedReference> prepared;
  const auto shared_reference = [&]() -> const match::PreparedReference* {
    if (own_windows || prepared) return prepared.get();
    std::optional<recon::GeoWindow> window;
    if (!c.prior.empty()) window = recon::parse_geo_window(c.prior);
    ref = load_reference(c, window, earth);  // a reference that cannot be read stops the run: it is every photo's
    note_reference(c, *ref);
    prepared = std::make_unique<match::PreparedReference>(*ref);
    return prepared.get();
  };
  std::string index = "photo,status,folder,method,valid_pixels,median_lat_deg,median_lon_deg,seconds,message\n";
  nlohmann::json features = nlohmann::json::array();
  std::vector<std::string> mosaics;
  size_t unverified_mosaics = 0;  // the first ones in `mosaics`
  size_t registered = 0, skipped = 0;
  Progress progress("register", photos.size(), !c.quiet);
  for (const fs::path& photo : photos) {
    const fs::path folder = fs::path(photo).replace_extension();
    RegisterCli pc = c;
    pc.query = (fs::path(c.query) / photo).string();
    pc.out = (out / folder).string();
    nlohmann::json summary;
    std::string message;
    bool ok = false;
    const fs::path done = out / folder / "summary.json";
    std::error_code ec;
    if (std::optional<nlohmann::json> kept = resuming ? registered_before(photo) : std::nullopt) {
      summary = std::move(*kept);
      ok = true;
      ++skipped;
      remove_stale_temporaries((out / folder).string());  // a run killed while writing it again
    }
    if (!ok) {
      // The summary there before this attempt (its inode: a new one is renamed into place), to tell
      // an earlier run's from this one's (clocks, a file server's above all, are no guide).
      struct stat before_attempt{};
      const bool had_summary = ::stat(done.c_str(), &before_attempt) == 0;
      const match::PreparedReference* shared = shared_reference();
      // The network, if the method has one, loaded once for every photo (the official one takes seconds
      // and gigabytes), when a photo first needs it (a rerun with every photo registered loads none).
      if (pipeline::uses_backbone(method) && !c.o.backbone_instance) c.o.backbone_instance = recon::make_backbone(c.o.backbone);
      pc.o.backbone_instance = c.o.backbone_instance;
      try {
        summary = register_photo(pc, earth, shared);
        ok = true;
      } catch (const std::exception& e) {  // a bad photo (or a filesystem error): recorded, and the run goes on
        message = e.what();
        if (message.rfind(pc.query, 0) != 0) message = pc.query + ": " + message;  // (a reference's error)
        std::fprintf(stderr, "failed: %s\n", message.c_str());
        summary = nlohmann::json::object();
        struct stat now{};
        const bool has_summary = ::stat(done.c_str(), &now) == 0;
        const bool earlier = has_summary && had_summary && now.st_ino == before_attempt.st_ino &&
                             now.st_dev == before_attempt.st_dev && now.st_mtime == before_attempt.st_mtime;
        if (has_summary && !earlier) {
          try {  // this registration's summary, for its method and time
            summary = io::read_json(done.string());
          } catch (const std::exception&) {
          }
        } else if (earlier) {
          // An earlier run's outputs, of a photo that has now failed before its own were written (it
          // cannot be read, say): they describe another file, and go.
          pipeline::remove_outputs(pc.out);
        }
      }
    }
    registered += ok;
    const auto num = [&](const nlohmann::json& j, const char* a, const char* b, const char* format) {
      if (!j.contains(a) || !j[a].is_object() || !j[a].contains(b) || !j[a][b].is_number()) return std::string();
      char text[40];
      std::snprintf(text, sizeof text, format, j[a][b].get<double>());
      return std::string(text);
    };
    const std::string status = !ok ? "failed" : summary.contains("unverified") ? "unverified" : "registered";
    index += csv_field(photo.string()) + "," + status + "," + csv_field(folder.string()) + "," +
             summary.value("method", c.o.method) + "," +
             (summary.contains("valid_pixels") && summary["valid_pixels"].is_number_unsigned()
                  ? std::to_string(summary["valid_pixels"].get<size_t>()) : "") + "," +
             num(summary, "median_gps", "lat_deg", "%.8f") + "," + num(summary, "median_gps", "lon_deg", "%.8f") + "," +
             num(summary, "timings", "total_s", "%.3f") + "," +
             csv_field(!message.empty() ? message : summary.value("unverified", std::string())) + "\n";
    write_text_atomically((out / "index.csv").string(), index);  // after each photo: a kill loses none
    std::fflush(stdout);
    if (ok) {
      try {
        const nlohmann::json fp = io::read_json((out / folder / "footprint.geojson").string());
        for (nlohmann::json f : fp.value("features", nlohmann::json::array())) {
          f["properties"]["photo"] = photo.string();
          f["properties"]["status"] = status;
          if (summary.contains("unverified")) f["properties"]["unverified"] = summary["unverified"];
          features.push_back(std::move(f));
        }
      } catch (const std::exception&) {  // a photo registered by an older skyreg, without a footprint
      }
      // Unverified photos go underneath: where one overlaps a registered photo, that one is seen.
      if (fs::exists(out / folder / "mosaic.tif", ec))
        mosaics.insert(status == "unverified" ? mosaics.begin() + long(unverified_mosaics++) : mosaics.end(),
                       (out / folder / "mosaic.tif").string());
    }
    progress.advance(1, photo.filename().string());
  }
  progress.finish();
  write_text_atomically((out / "footprints.geojson").string(),
                        nlohmann::json{{"type", "FeatureCollection"}, {"features", features}}.dump(1) + "\n");
  std::error_code ec;
  fs::remove(out / "mosaic.vrt", ec);  // an earlier run's, which may list photos no longer registered
  std::string mosaic_note;
  if (!mosaics.empty()) {
    try {
      io::write_mosaic_vrt((out / "mosaic.vrt").string(), mosaics);
      mosaic_note = ", mosaic.vrt";
    } catch (const Error& e) {  // the photos' own outputs stand; only the one layer over them is missing
      std::fprintf(stderr, "note: no mosaic.vrt: %s\n", e.what());
    }
  }
  const size_t n = photos.size();
  std::printf("registered %zu of %zu photos%s -> %s/ (index.csv, footprints.geojson%s)\n", registered, n,
              skipped ? (" (" + std::to_string(skipped) + " by an earlier run)").c_str() : "", c.out.c_str(),
              mosaic_note.c_str());
  if (registered < n)
    fail(std::to_string(n - registered) + " of " + std::to_string(n) + " photos were not registered: see " +
         (out / "index.csv").string() + " (a rerun of the same command retries them)");
  return 0;
}

int run_register(RegisterCli c) {
  std::error_code ec;
  if (fs::is_directory(c.query, ec)) return run_register_folder(std::move(c));
  prepare_options(c);
  register_photo(c, geo::EarthModel::parse(c.earth), nullptr);
  return 0;
}

struct BenchCli {
  std::string data, out, methods = "pointmap-anchored,homography,center", split = "test", shard = "0/1",
                         earth = "sphere", weights, device = "cpu", heading;
  pipeline::RegisterOptions o;
  bool quiet = false;
};

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> v;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');)
    if (!x.empty()) v.push_back(x);
  return v;
}

// Error CDFs of every method, as a PNG (OpenCV drawing: no plotting dependency for one figure).
void write_cdf_png(const std::map<std::string, eval::EvalReport>& reports, const std::string& path) {
  const int W = 720, H = 480, L = 70, R = 20, T = 30, B = 60;
  cv::Mat img(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  const double xmax = 100;  // metres
  auto px = [&](double e, double f) {
    return cv::Point(L + int((W - L - R) * std::min(e, xmax) / xmax), H - B - int((H - T - B) * f));
  };
  cv::rectangle(img, px(0, 0), px(xmax, 1), cv::Scalar(0, 0, 0));
  for (int e = 0; e <= 100; e += 20) {
    cv::line(img, px(e, 0), px(e, 1), cv::Scalar(225, 225, 225));
    cv::putText(img, std::to_string(e), px(e, 0) + cv::Point(-8, 20), cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0});
  }
  for (int f = 0; f <= 100; f += 25)
    cv::putText(img, std::to_string(f) + "%", px(0, f / 100.0) + cv::Point(-50, 5), cv::FONT_HERSHEY_SIMPLEX, 0.45,
                {0, 0, 0});
  cv::putText(img, "pixel-wise geodetic error (m)", {L + 180, H - 15}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {0, 0, 0});
  const cv::Scalar colours[] = {{200, 60, 20}, {20, 120, 220}, {40, 170, 40}, {160, 40, 160}, {0, 0, 0}};
  int k = 0;
  for (const auto& [method, r] : reports) {
    std::vector<double> ge;
    for (const auto& row : r.rows) ge.push_back(row.dense ? row.dense->median_m : INFINITY);
    std::sort(ge.begin(), ge.end());
    const cv::Scalar c = colours[k % 5];
    cv::Point prev = px(0, 0);
    for (size_t i = 0; i < ge.size(); ++i) {
      if (!std::isfinite(ge[i])) break;
      const cv::Point a = px(ge[i], double(i) / ge.size()), b = px(ge[i], double(i + 1) / ge.size());
      cv::line(img, prev, a, c, 2);
      cv::line(img, a, b, c, 2);
      prev = b;
    }
    cv::line(img, prev, cv::Point(px(xmax, 0).x, prev.y), c, 2);
    cv::putText(img, method, {L + 10, T + 20 + 20 * k}, cv::FONT_HERSHEY_SIMPLEX, 0.5, c, 1);
    ++k;
  }
  io::write_image(path, img);
}

// Seconds per query of each method (summary.json's total_s; registrations that failed count, files
// that could not be read have no time): median, 90th percentile (nearest rank) and the slowest.
std::string timing_table(const std::map<std::string, std::vector<double>>& seconds) {
  std::string s = "\ntime per query (s; failed registrations included)\n";
  char line[160];
  std::snprintf(line, sizeof line, "%-20s %8s %8s %8s\n", "method", "median", "p90", "max");
  s += line;
  for (auto [m, t] : seconds) {
    if (t.empty()) continue;
    std::sort(t.begin(), t.end());
    const auto at = [&](double q) { return t[std::min(t.size() - 1, size_t(std::ceil(q * double(t.size()))) - 1)]; };
    std::snprintf(line, sizeof line, "%-20s %8.2f %8.2f %8.2f\n", m.c_str(), at(0.5), at(0.9), t.back());
    s += line;
  }
  return s;
}

// pnp-dem's summaries against the true query cameras (pnp_true_camera, when the data have them):
// which failures the search missed (the reference rendered from the true camera matches the query
// well enough for the last test) and which the matches could not support, and how far the cameras
// it found are from the true ones. Empty when no summary has the check.
std::string true_camera_table(const std::map<std::string, nlohmann::json>& summaries) {
  std::string s;
  char line[256];
  for (const auto& [m, list] : summaries) {
    int failed = 0, missed = 0, registered = 0;
    std::vector<double> offsets;
    for (const auto& q : list) {
      if (!q.contains("pnp_true_camera")) continue;
      const auto& t = q["pnp_true_camera"];
      if (q.value("ok", false)) {
        ++registered;
        if (t.contains("found_offset_m")) offsets.push_back(t["found_offset_m"].get<double>());
      } else {
        ++failed;
        missed += t.value("passes_render_test", false);
      }
    }
    if (failed + registered == 0) continue;
    if (s.empty()) {
      s = "\nagainst the true query cameras (failed: does the reference rendered from the true camera pass the last "
          "test?)\n";
      std::snprintf(line, sizeof line, "%-20s %10s %6s %13s %10s %14s %14s\n", "method", "registered", "failed",
                    "search missed", "no support", "offset med (m)", "offset max (m)");
      s += line;
    }
    std::sort(offsets.begin(), offsets.end());
    const double med = offsets.empty() ? NAN : offsets[(offsets.size() - 1) / 2], max = offsets.empty() ? NAN : offsets.back();
    std::snprintf(line, sizeof line, "%-20s %10d %6d %13d %10d %s %s\n", m.c_str(), registered, failed, missed,
                  failed - missed, eval::fixed_or_dash(med, 14).c_str(), eval::fixed_or_dash(max, 14).c_str());
    s += line;
  }
  return s;
}

std::string bench_tables(const std::map<std::string, eval::EvalReport>& reports) {
  std::string s;
  char line[256];
  for (const char* which : {"pixel-wise", "median-GPS"}) {
    std::snprintf(line, sizeof line, "\n%s geo-registration\n%-20s %6s %6s %9s %6s %6s %6s %6s\n", which, "method",
                  "images", "fail", "GE (m)", "R@20", "R@30", "R@40", "R@50");
    s += line;
    for (const auto& [m, r] : reports) {
      const eval::ProtocolSummary& p = std::string(which) == "pixel-wise" ? r.dense : r.median_gps;
      std::snprintf(line, sizeof line, "%-20s %6zu %6zu %s %6.2f %6.2f %6.2f %6.2f\n", m.c_str(), p.total,
                    p.missing + p.failed, eval::fixed_or_dash(p.mean_ge_m, 9).c_str(), 100 * p.recall[0],
                    100 * p.recall[1], 100 * p.recall[2], 100 * p.recall[3]);
      s += line;
    }
  }
  return s;
}

// The heading a drone's EXIF would give, from the query's true camera (camera::view_heading_deg,
// pnp-dem's own convention), off by a seeded uniform error within +-max_error_deg (the same for the
// same query name).
double true_heading_deg(const camera::PinholeCamera& cam, const geo::EarthModel& earth, const std::string& query,
                        double max_error_deg) {
  const geo::EnuFrame at(earth.to_geodetic(cam.center()), earth);
  const double az = camera::view_heading_deg(at.enu_to_ecef_rotation().transpose() * cam.rotation());
  const double u = double(std::hash<std::string>{}(query) % 1000003) / 1000003.0;  // in [0, 1)
  return az + max_error_deg * (2 * u - 1);
}

// --heading truth[:MAX_ERROR_DEG] -> the error's bound (0 when exact); throws on anything else.
double parse_truth_heading(const std::string& h) {
  if (h == "truth") return 0;
  if (h.rfind("truth:", 0) == 0) {
    const double e = parse_number(h.substr(6), "--heading truth:");
    if (e >= 0 && e <= 180) return e;
  }
  fail("--heading must be truth or truth:MAX_ERROR_DEG (0-180), got '" + h + "'");
}

int run_bench(BenchCli c) {
  pipeline::check_options(c.o);
  const double heading_error = c.heading.empty() ? 0 : parse_truth_heading(c.heading);
  const geo::EarthModel earth = geo::EarthModel::parse(c.earth);
  const auto manifest = io::read_json(c.data + "/manifest.json");
  int shard_i = 0, shard_n = 1;
  eval::parse_shard(c.shard, shard_i, shard_n);
  std::vector<nlohmann::json> pairs;
  // --split names a split of the manifest (test, train), all, or the data set's preset (urban, ...).
  const bool whole = c.split == "all" || c.split == manifest.value("preset", std::string());
  for (const auto& p : manifest.at("pairs"))
    if (whole || p.value("split", "") == c.split) pairs.push_back(p);
  if (pairs.empty()) fail(c.data, "no query -> reference pairs in split '" + c.split + "'");
  if (manifest.contains("earth") && manifest["earth"].is_string()) {  // synth and build say which model their files use
    const geo::EarthModel data_earth = geo::EarthModel::parse(manifest["earth"].get<std::string>());
    if (data_earth.is_sphere() != earth.is_sphere())
      fail(c.data, "its files are on " + data_earth.name() + "; --earth " + earth.name() +
                       " would mix Earth models (give --earth " + data_earth.name() + ")");
  }
  const std::vector<std::string> methods = split_list(c.methods);
  c.o.backbone = pipeline::backbone_spec(c.o.backbone, c.weights, c.device);
  for (const auto& m : methods)
    if (pipeline::uses_backbone(m) && c.o.pointmaps.empty() && !c.o.backbone_instance)
      c.o.backbone_instance = recon::make_backbone(c.o.backbone);  // loaded once for every query
  for (const auto& m : methods)
    if (std::find(pipeline::method_names().begin(), pipeline::method_names().end(), m) == pipeline::method_names().end())
      fail("unknown method '" + m + "' (use pointmap, pointmap-anchored, homography, pnp-dem, mast3r-pnp or center)");
  // Said before the first query rather than as the same failure for every one of them.
  const bool no_descriptors = c.o.backbone == "oracle" || c.o.backbone.rfind("noisy", 0) == 0;
  if (no_descriptors && std::find(methods.begin(), methods.end(), "mast3r-pnp") != methods.end())
    fail("mast3r-pnp needs a backbone with descriptors (oracle-desc[:noise=..] or mast3r); --backbone " +
         c.o.backbone + " gives none");
  // Shards share --out (their predictions are different files) but each writes its own tables,
  // summaries and evaluation, which `skyreg eval-merge` joins exactly.
  const std::string suffix = shard_n > 1 ? ".shard-" + std::to_string(shard_i) + "-of-" + std::to_string(shard_n) : "";
  size_t in_shard = 0;
  for (size_t i = 0; i < pairs.size(); ++i) in_shard += int(i % size_t(shard_n)) == shard_i;
  if (in_shard == 0) fail("shard " + c.shard + " has no pairs (the split has " + std::to_string(pairs.size()) + ")");
  fs::create_directories(c.out);
  // An earlier run's tables and evaluations go first: a run cut short then leaves predictions and no
  // evaluation, never new predictions beside tables that describe the old ones.
  {
    std::error_code ec;
    for (const std::string& f : {"tables" + suffix + ".txt", "error_cdf" + suffix + ".png"}) fs::remove(fs::path(c.out) / f, ec);
    for (const auto& method : methods)
      for (const std::string& f : {"eval" + suffix + ".json", "per_image" + suffix + ".csv", "summaries" + suffix + ".json"})
        fs::remove(fs::path(c.out) / method / f, ec);
  }
  // The reference of the pairs at hand, and what matching derives from it (keypoints, surface mesh),
  // shared by its queries. Only the last one is kept: a benchmark lists a reference's queries
  // together, and a real-size tile with its derived data takes hundreds of MB (SkyReg's urban split
  // has 390 of them).
  std::string ref_key;
  std::unique_ptr<recon::GeoReference> ref;
  std::unique_ptr<match::PreparedReference> prepared;
  std::map<std::string, eval::EvalReport> reports;
  std::map<std::string, std::vector<double>> seconds;  // per method: each query's total_s
  std::map<std::string, nlohmann::json> all_summaries;
  for (const auto& method : methods) {
    Progress progress("bench " + method, in_shard, !c.quiet);
    fs::create_directories(fs::path(c.out) / method / "predictions");
    size_t failed = 0;
    nlohmann::json summaries = nlohmann::json::array();
    for (size_t i = 0; i < pairs.size(); ++i) {
      if (int(i % size_t(shard_n)) != shard_i) continue;
      const auto& p = pairs[i];
      const std::string qrel = p.at("query").get<std::string>(), rrel = p.at("reference").get<std::string>();
      nlohmann::json s = {{"query", qrel}};
      const fs::path pred = fs::path(c.out) / method / "predictions" / qrel;
      // A failure leaves no prediction, not the one an earlier run into this folder wrote.
      const auto drop_stale_prediction = [&] {
        std::error_code ec;
        fs::remove(pred, ec);
      };
      try {
        if (!prepared || ref_key != rrel) {  // prepared is the last part made: a failed load leaves none
          prepared.reset();
          ref.reset();
          ref_key.clear();
          const fs::path rp = fs::path(c.data) / rrel;
          if (rp.extension() == ".npz") {
            const fs::path img = rp.parent_path().parent_path() / "GT_Sat_Images" / (rp.stem().string() + ".png");
            ref = std::make_unique<recon::GeoReference>(recon::load_frame_reference(img.string(), rp.string(), earth));
          } else {
            ref = std::make_unique<recon::GeoReference>(
                recon::load_tile_reference(rp.string(), (rp.parent_path() / "dsm.tif").string(), earth));
          }
          prepared = std::make_unique<match::PreparedReference>(*ref);
          ref_key = rrel;
        }
        const cv::Mat q = io::read_image_bgr((fs::path(c.data) / p.at("query_image").get<std::string>()).string());
        std::optional<camera::PinholeCamera> truth_camera;
        const io::LatLonMap truth =
            io::read_ground_truth_npz((fs::path(c.data) / qrel).string(), earth, /*with_alt=*/true, &truth_camera);
        const pipeline::RegisterResult r = pipeline::register_query(
            q, *prepared, &truth,
            [&] {
              pipeline::RegisterOptions o = c.o;
              o.method = method;
              if (!c.heading.empty()) {
                if (!truth_camera) throw Error(qrel + ": --heading truth needs the query's camera in its NPZ");
                o.match.heading_prior_deg = true_heading_deg(*truth_camera, earth, qrel, heading_error);
              }
              return o;
            }(),
            truth_camera ? &*truth_camera : nullptr);
        s = r.summary;
        s["query"] = qrel;
        if (r.ok) {
          fs::create_directories(pred.parent_path());
          io::write_latlon_npz(pred.string(), r.latlon, true, ref->grid ? nullptr : &earth);  // as register does
        } else {
          ++failed;
          drop_stale_prediction();
          std::fprintf(stderr, "failed (%s): %s: %s\n", method.c_str(), qrel.c_str(), r.failure.c_str());
        }
      } catch (const std::exception& e) {  // a bad file (or a filesystem error): counted, and the benchmark goes on
        ++failed;
        drop_stale_prediction();
        s["ok"] = false;
        s["failure"] = e.what();
        std::fprintf(stderr, "failed (%s): %s: %s\n", method.c_str(), qrel.c_str(), e.what());
      }
      if (s.contains("timings") && s["timings"].contains("total_s")) seconds[method].push_back(s["timings"]["total_s"]);
      summaries.push_back(s);
      progress.advance(1, qrel);
    }
    progress.finish();
    io::write_json((fs::path(c.out) / method / ("summaries" + suffix + ".json")).string(), summaries);
    all_summaries[method] = summaries;
    eval::EvalOptions eo;
    eo.gt = c.data;
    eo.pred = (fs::path(c.out) / method / "predictions").string();
    fs::create_directories(eo.pred);
    for (const auto& p : pairs) eo.gt_files.push_back(p.at("query").get<std::string>());
    eo.shard_index = shard_i;  // the same pairs as above, indexed in the whole list: shards merge exactly
    eo.shard_count = shard_n;
    eo.earth = earth;
    eo.progress = false;
    eval::EvalReport rep = eval::run_eval(eo);
    io::write_json((fs::path(c.out) / method / ("eval" + suffix + ".json")).string(), eval::to_json(rep));
    write_text_atomically((fs::path(c.out) / method / ("per_image" + suffix + ".csv")).string(), eval::to_csv(rep));
    reports.emplace(method, std::move(rep));
  }
  const std::string tables = bench_tables(reports) + timing_table(seconds) + true_camera_table(all_summaries);
  write_text_atomically((fs::path(c.out) / ("tables" + suffix + ".txt")).string(), tables);
  write_cdf_png(reports, (fs::path(c.out) / ("error_cdf" + suffix + ".png")).string());
  if (shard_n > 1)
    std::printf("%s\n(split %s, shard %s: %zu of %zu pairs; failures count as misses in recall)\n"
                "-> %s/{tables%s.txt,error_cdf%s.png,<method>/eval%s.json}\n"
                "all shards together: skyreg eval-merge %s/<method>/eval.shard-*-of-%d.json\n",
                tables.c_str(), c.split.c_str(), c.shard.c_str(), in_shard, pairs.size(), c.out.c_str(), suffix.c_str(),
                suffix.c_str(), suffix.c_str(), c.out.c_str(), shard_n);
  else
    std::printf("%s\n(split %s, %zu pairs; failures count as misses in recall)\n-> %s/{tables.txt,error_cdf.png,<method>/}\n",
                tables.c_str(), c.split.c_str(), pairs.size(), c.out.c_str());
  return 0;
}
}  // namespace

namespace {
// The feature matching of homography and pnp-dem, the same for register and bench.
void add_matching_options(CLI::App* s, match::MatchOptions& m) {
  s->add_option("--detector", m.detector,
                "homography and pnp-dem: sift, orb, akaze, asift, or a learned one (libtorch): aliked-n16, "
                "aliked-n16rot, aliked-t16, sift-hardtfeat (SIFT keypoints, HardTFeat descriptors); or float-descriptor "
                "ones joined by + for the union of their matches (sift+aliked-n16rot)")
      ->capture_default_str();
  s->add_option("--query-rotations", m.query_rotations_deg,
                "matching: turns of the query in degrees clockwise to detect on (default: none for sift, orb, akaze, "
                "asift and sift-hardtfeat; for aliked the --heading prior, else every 45 deg, 60 for aliked-n16rot)")
      ->delimiter(',');
  s->add_option("--query-tilts", m.query_tilts,
                "matching: vertical stretches of the query to detect on (1 = the image itself)")
      ->delimiter(',')
      ->capture_default_str();
  s->add_option("--ratio", m.ratio, "matching: Lowe's ratio test")->capture_default_str();
  s->add_option("--matching", m.matching,
                "matching: ratio (Lowe's test), mutual (mutual nearest neighbours), or auto: mutual for the aliked "
                "detectors, ratio for the others (each part of a combination by its own)")
      ->capture_default_str();
  s->add_option("--budget-s", m.budget_s,
                "pnp-dem, mast3r-pnp: stop the camera search once the registration has taken this many seconds, "
                "and fail saying so (0: no limit)")
      ->capture_default_str();
  s->add_option("--max-features", m.max_features,
                "matching: keypoints kept per image, strongest first (0: no cap); a reference over 1 Mpx keeps "
                "as many per Mpx")
      ->capture_default_str();
  s->add_option("--match-max-side", m.max_side,
                "homography and pnp-dem match a larger query scaled down to this long side (0: full size); "
                "the results cover every pixel")
      ->capture_default_str();
}
// The point-map methods' confidence threshold (MASt3R's confidences are 1 + exp(x), so >= 1).
void add_min_conf_option(CLI::App* s, double& min_conf) {
  s->add_option("--min-conf", min_conf,
                "point-map methods: query and reference pixels whose confidence is below this are invalid (MASt3R's "
                "are >= 1; the oracle's 1)")
      ->capture_default_str();
}
}  // namespace

void add_register_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<RegisterCli>();
  CLI::App* s = app.add_subcommand("register", "Per-pixel lat/lon of a drone image against a geodetic reference");
  s->add_option("--query", c->query,
                "drone image (PNG/JPEG/TIFF), or a folder of them: each into --out/NAME/, with index.csv and "
                "footprints.geojson; a rerun registers what is not yet")
      ->required();
  s->add_option("--reference", c->reference,
                "reference: orthophoto (GeoTIFF, COG, VRT, ...; 8-bit, 16-bit or float) in any CRS, or the image "
                "of --ref-npz")
      ->required();
  s->add_option("--dem", c->dem,
                "surface model (DSM/DEM) in any CRS and on any grid, warped onto the tile's; without it only "
                "homography and center run, or give --ground-alt");
  s->add_option("--ground-alt", c->ground_alt, "no DSM: flat ground at this height (metres) for the 3D methods");
  s->add_option("--dem-unit", c->dem_unit,
                "height unit of the DSM when it declares none or a wrong one: m, ft or ftUS");
  s->add_option("--prior", c->prior,
                "read only the tile around LAT,LON[,RADIUS_M] (default radius 250 m), or exif[,RADIUS_M] for the "
                "photo's GPS; needed for tiles too large to read whole");
  s->add_option("--max-ref-side", c->max_ref_side,
                "a tile or window with a longer side is read at a coarser resolution (from overviews); 0: native")
      ->capture_default_str();
  s->add_option("--focal", c->focal, "pnp-dem: the query's focal length in pixels (within 15%), or exif");
  s->add_option("--heading", c->heading,
                "pnp-dem: the view's heading in degrees clockwise from north (within 30 deg), or exif (gimbal yaw)");
  s->add_option("--ref-npz", c->ref_npz, "frame NPZ of a perspective reference (depth + ECEF camera)");
  s->add_option("--method", c->o.method, "pointmap, pointmap-anchored, homography, pnp-dem, mast3r-pnp (the backbone's descriptor matches, then "
                "pnp-dem's search) or center")->capture_default_str();
  s->add_option("--backbone", c->o.backbone,
                "oracle, noisy[:scale=..,rot_deg=..,depth=..,outliers=..,seed=..], oracle-desc[:noise=..] (with "
                "descriptors, for mast3r-pnp), mast3r (with --weights) or torchscript:FILE")
      ->capture_default_str();
  s->add_option("--weights", c->weights, "checkpoint of the mast3r backbone (.safetensors or a PyTorch .pth)");
  s->add_option("--device", c->device, "device of the learned backbones: cpu or cuda")->capture_default_str();
  s->add_option("--pointmaps", c->o.pointmaps, "point maps computed elsewhere (NPZ/safetensors) instead of a backbone");
  add_min_conf_option(s, c->o.min_conf);
  s->add_option("--query-npz", c->query_npz, "the query's ground truth (for the oracle backbones)");
  add_matching_options(s, c->o.match);
  s->add_option("--earth", c->earth, "earth model: sphere (SkyReg) or wgs84")->capture_default_str();
  s->add_option("--out", c->out, "output folder")->required();
  s->add_flag("-q,--quiet", c->quiet, "a --query folder: no progress bar");
  s->callback([c, s, &run] {
    c->settings = s->config_to_str(/*default_also=*/true);
    run = [c] { return run_register(*c); };
  });
}

void add_bench_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<BenchCli>();
  CLI::App* s = app.add_subcommand("bench", "Register every query of a benchmark with several methods and evaluate");
  s->add_option("--data", c->data, "folder with manifest.json (skyreg synth output)")->required();
  s->add_option("--methods", c->methods, "comma-separated methods")->capture_default_str();
  s->add_option("--split", c->split, "test, train, all, or the data set's preset (urban, suburban, ...)")->capture_default_str();
  s->add_option("--backbone", c->o.backbone, "for the point-map methods and mast3r-pnp (oracle, noisy[:..], oracle-desc[:..], mast3r, torchscript:FILE)")
      ->capture_default_str();
  s->add_option("--weights", c->weights, "checkpoint of the mast3r backbone (.safetensors or a PyTorch .pth)");
  s->add_option("--device", c->device, "device of the learned backbones: cpu or cuda")->capture_default_str();
  add_min_conf_option(s, c->o.min_conf);
  add_matching_options(s, c->o.match);
  s->add_option("--heading", c->heading,
                "homography and pnp-dem: the heading prior from each query's true camera, as EXIF would give it: "
                "truth, or truth:E with a seeded error within +-E degrees");
  s->add_option("--shard", c->shard,
                "pairs i, i+n, ... (0-based i/n); each shard's tables and eval.json get a .shard-i-of-n suffix, "
                "joined by skyreg eval-merge")
      ->capture_default_str();
  s->add_option("--earth", c->earth, "earth model")->capture_default_str();
  s->add_option("--out", c->out, "output folder")->required();
  s->add_flag("-q,--quiet", c->quiet, "no progress bar");
  s->callback([c, &run] { run = [c] { return run_bench(*c); }; });
}

}  // namespace skyreg::app
