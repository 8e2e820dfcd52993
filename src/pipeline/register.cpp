#include "skyreg/pipeline/register.hpp"

#include <algorithm>
#include <chrono>
#include <optional>
#include <sstream>
#include <cmath>
#include <filesystem>
#include <Eigen/Core>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/core/timing.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/eval/protocol.hpp"
#include "skyreg/geo/distance.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/match/descriptor_matching.hpp"
#include "skyreg/match/pnp_dem.hpp"
#include "skyreg/recon/focal.hpp"
#include "skyreg/recon/pointmaps.hpp"

namespace skyreg::pipeline {

const std::vector<std::string>& method_names() {
  static const std::vector<std::string> m{"pointmap", "pointmap-anchored", "homography", "pnp-dem", "mast3r-pnp",
                                          "center"};
  return m;
}

bool needs_heights(const std::string& method) { return method != "homography" && method != "center"; }

bool uses_backbone(const std::string& method) {
  return method == "pointmap" || method == "pointmap-anchored" || method == "mast3r-pnp";
}

namespace {

// valid_pixels and median_gps of a registration's lat/lon map; none valid is a failure.
void summarise_pixels(RegisterResult& r) {
  size_t valid = 0;
  for (uint8_t v : r.latlon.valid.data) valid += v;
  r.summary["valid_pixels"] = valid;
  if (!valid) throw Error("no query pixel lands on the reference");
  double lat = 0, lon = 0;
  eval::median_point(r.latlon, lat, lon);
  r.summary["median_gps"] = {{"lat_deg", lat}, {"lon_deg", lon}};
}

using Clock = std::chrono::steady_clock;

// The query camera a registration implies, for summary.json (its focal and pose, as pnp-dem reports
// its own): fitted to up to ~1000 of the registered pixels on a regular grid and their ECEF points.
// A registration without a camera that fits (all pixels on one point, say) is still a registration.
void add_query_camera(const io::LatLonMap& m, const geo::EarthModel& earth, nlohmann::json& summary) {
  size_t valid = 0;
  for (const uint8_t v : m.valid.data) valid += v;
  if (m.alt.empty() || valid == 0) return;  // (no heights: a reference without a surface)
  const int step = std::max(1, int(std::ceil(std::sqrt(double(valid) / 1000.0))));
  std::vector<cv::Point2f> pixels;
  std::vector<Eigen::Vector3d> points;
  for (int v = 0; v < m.rows(); v += step)
    for (int u = 0; u < m.cols(); u += step)
      if (m.valid(v, u) && std::isfinite(m.alt(v, u))) {
        pixels.emplace_back(float(u), float(v));
        points.push_back(earth.to_ecef({m.lat(v, u), m.lon(v, u), m.alt(v, u)}));
      }
  const std::optional<match::CameraFit> fit = match::fit_camera_to_points(pixels, points, m.cols(), m.rows(), earth);
  if (!fit) {
    summary["camera_fit"] = {{"points", pixels.size()}, {"failure", "no pinhole camera explains the registered pixels"}};
    return;
  }
  summary["focal_px"] = fit->camera.K(0, 0);
  std::vector<double> pose(fit->camera.cam2world.data(), fit->camera.cam2world.data() + 16);
  summary["cam2world_colmajor"] = pose;
  summary["camera_fit"] = {{"points", fit->points}, {"inliers", fit->inliers}, {"reprojection_px", fit->rms_px}};
}
// The backbone made once for a whole bench, or one for this registration.
std::shared_ptr<const recon::Backbone> backbone_of(const RegisterOptions& o) {
  return o.backbone_instance ? o.backbone_instance : std::shared_ptr<const recon::Backbone>(recon::make_backbone(o.backbone));
}

// The query at the matching methods' working size: scaled down (INTER_AREA) so that its long side
// is at most `max_side`. A 12 MP drone photo gives SIFT no more useful matches than 2 MP (the
// features are capped), while pnp-dem's renderings and descriptor matching grow with the pixels.
// `sx`, `sy` map full-size to working pixels, centre to centre: x_w = (x + 0.5) sx - 0.5.
struct WorkingQuery {
  cv::Mat image;
  double sx = 1, sy = 1;
  bool scaled() const { return sx != 1 || sy != 1; }
  cv::Point2f working_pixel(const cv::Point2f& full) const {
    return {float((full.x + 0.5) * sx - 0.5), float((full.y + 0.5) * sy - 0.5)};
  }
  // Full-size to working pixels and back, as 3x3 homogeneous maps (and the first as OpenCV's, for
  // homographies).
  Eigen::Matrix3d working_from_full() const {
    Eigen::Matrix3d A;
    A << sx, 0, 0.5 * sx - 0.5, 0, sy, 0.5 * sy - 0.5, 0, 0, 1;
    return A;
  }
  cv::Matx33d working_from_full_cv() const {
    cv::Matx33d m;
    cv::eigen2cv(working_from_full(), m);
    return m;
  }
  Eigen::Matrix3d full_from_working() const {
    Eigen::Matrix3d A;
    A << 1 / sx, 0, 0.5 / sx - 0.5, 0, 1 / sy, 0.5 / sy - 0.5, 0, 0, 1;
    return A;
  }
};
nlohmann::json surface_json(const recon::SurfaceSource& s) {
  nlohmann::json j = {{"kind", s.kind}};
  if (!s.path.empty()) j["path"] = s.path;
  if (s.kind == "dsm") {
    j["warped_onto_tile_grid"] = s.warped;
    j["unit"] = s.unit;
    j["unit_m"] = s.unit_m;
    j["unit_from"] = s.unit_from;
    j["uncovered_pixels"] = s.uncovered_pixels;
  }
  if (s.kind == "flat") j["ground_alt_m"] = s.flat_alt_m;
  if (s.kind == "none") j["note"] = "no heights: lat/lon only (homography, center)";
  return j;
}

nlohmann::json tile_read_json(const recon::TileRead& t) {
  nlohmann::json j = {{"crs", t.crs_name},
                      {"file_size", {t.file_width, t.file_height}},
                      {"window", {t.x0, t.y0, t.w, t.h}},
                      {"scale", t.scale},
                      {"overviews", t.overviews}};
  if (!t.mirrored.empty()) j["mirrored"] = t.mirrored;
  j["rgb_bands"] = {t.rgb_bands[0] + 1, t.rgb_bands[1] + 1, t.rgb_bands[2] + 1};  // 1-based, as GDAL counts
  j["rgb_from"] = t.rgb_from;
  return j;
}

// Which features and matching homography or pnp-dem used: the detector, and where they are not
// SIFT's defaults, the query's turns and the matching rule.
void describe_matching(const match::MatchOptions& m, nlohmann::json& summary) {
  summary["detector"] = m.detector;
  const std::vector<double> turns = match::query_rotations(m);
  if (turns != std::vector<double>{0.0}) summary["query_rotations_deg"] = turns;
  std::string rules;  // per part of a combination: "ratio+mutual"
  for (const bool mutual : match::mutual_matching_by_part(m)) rules += std::string(rules.empty() ? "" : "+") + (mutual ? "mutual" : "ratio");
  summary["matching"] = rules;
}

WorkingQuery working_query(const cv::Mat& query, int max_side) {
  const int side = std::max(query.cols, query.rows);
  if (max_side <= 0 || side <= max_side) return {query, 1.0, 1.0};
  const double s = double(max_side) / side;
  WorkingQuery w;
  cv::resize(query, w.image, cv::Size(std::max(1, int(std::lround(query.cols * s))), std::max(1, int(std::lround(query.rows * s)))),
             0, 0, cv::INTER_AREA);
  w.sx = double(w.image.cols) / query.cols;  // the scales the rounded size really has
  w.sy = double(w.image.rows) / query.rows;
  return w;
}
}  // namespace

void check_options(const RegisterOptions& o) {
  const auto number = [](double x) {
    std::ostringstream s;
    s << x;
    return s.str();
  };
  if (!(o.min_conf >= 0)) fail("--min-conf must be at least 0, got " + number(o.min_conf));
  if (o.match.max_features < 0 || o.match.max_features > 1000000)
    fail("--max-features must be between 0 (no cap) and 1000000, got " + number(o.match.max_features));
  if (o.match.max_side < 0) fail("--match-max-side must be at least 0 (0: full size), got " + number(o.match.max_side));
  if (!(o.match.ratio > 0 && o.match.ratio <= 1)) fail("--ratio must be in (0, 1], got " + number(o.match.ratio));
  if (o.match.matching != "auto" && o.match.matching != "ratio" && o.match.matching != "mutual")
    fail("--matching must be ratio, mutual or auto, got '" + o.match.matching + "'");
  for (const double r : o.match.query_rotations_deg)
    if (!(std::abs(r) <= 360)) fail("--query-rotations must be degrees within +-360, got " + number(r));
  if (!(o.match.budget_s >= 0 && o.match.budget_s < 1e7))
    fail("--budget-s must be seconds, at least 0 (0: no limit), got " + number(o.match.budget_s));
  if (!(o.match.focal_prior_px >= 0 && o.match.focal_prior_px < 1e6))
    fail("--focal must be a focal length in pixels over 0, got " + number(o.match.focal_prior_px));
  if (!std::isnan(o.match.heading_prior_deg) && !(std::abs(o.match.heading_prior_deg) <= 360))
    fail("--heading must be degrees clockwise from north (-360 to 360), got " + number(o.match.heading_prior_deg));
}

RegisterResult register_query(const cv::Mat& query, const recon::GeoReference& ref, const io::LatLonMap* truth,
                              const RegisterOptions& o, const camera::PinholeCamera* truth_camera) {
  return register_query(query, match::PreparedReference(ref), truth, o, truth_camera);
}

RegisterResult register_query(const cv::Mat& query, const match::PreparedReference& prepared,
                              const io::LatLonMap* truth, const RegisterOptions& o,
                              const camera::PinholeCamera* truth_camera) {
  check_options(o);
  const recon::GeoReference& ref = prepared.reference();
  if (std::find(method_names().begin(), method_names().end(), o.method) == method_names().end())
    fail("unknown method '" + o.method + "' (use pointmap, pointmap-anchored, homography, pnp-dem, mast3r-pnp or center)");
  if (query.empty()) fail("empty query image");
  if (!ref.surface.has_heights() && needs_heights(o.method))
    fail(o.method + " needs the reference's heights: give --dem DSM.tif, or --ground-alt H for flat ground at H "
                    "metres (homography and center need none)");
  RegisterResult r;
  nlohmann::json timings = nlohmann::json::object();
  r.summary = {{"method", o.method}, {"query_size", {query.cols, query.rows}}, {"reference_size", {ref.width(), ref.height()}},
               {"reference_kind", ref.grid ? "orthographic tile" : "perspective view"},
               {"surface", surface_json(ref.surface)}};
  if (ref.tile_read) r.summary["reference_grid"] = tile_read_json(*ref.tile_read);
  if (o.match.focal_prior_px > 0) r.summary["focal_prior_px"] = o.match.focal_prior_px;
  if (!std::isnan(o.match.heading_prior_deg)) r.summary["heading_prior_deg"] = o.match.heading_prior_deg;
  const auto t0 = Clock::now();
  double excluded_s = 0;  // measuring, not registering (pnp-dem's true-camera check)
  try {
    if (o.method == "center") {
      r.latlon = match::transfer_centre(query.cols, query.rows, ref);
      timings["transfer_s"] = seconds_since(t0);
    } else if (o.method == "pnp-dem" || o.method == "mast3r-pnp") {
      const match::ReferenceSurface& surface = prepared.surface();  // for the camera search and the ray cast
      timings["surface_mesh_s"] = seconds_since(t0);  // ~0 when an earlier query against the reference built it
      const WorkingQuery w = working_query(query, o.match.max_side);
      match::MatchOptions mo = o.match;
      mo.started = t0;  // --budget-s counts the whole registration (the network's pass included)
      if (o.method == "mast3r-pnp") {  // the search's seeds: reciprocal nearest neighbours of the backbone's descriptors
        const auto t_b = Clock::now();
        const std::shared_ptr<const recon::Backbone> backbone = backbone_of(o);
        r.summary["backbone"] = backbone->name();
        const recon::PointMaps p = backbone->predict({query, &ref, truth, truth_camera});
        if (p.query_desc.empty() || p.ref_desc.empty())
          throw Error("mast3r-pnp needs a backbone with descriptors (mast3r with a descriptor head, or oracle-desc); " +
                      backbone->name() + " gives none");
        timings["backbone_s"] = seconds_since(t_b);
        const auto t_nn = Clock::now();
        auto m = std::make_shared<match::Matches>(match::reciprocal_matches(p.query_desc, p.ref_desc));
        for (cv::Point2f& q : m->query) q = w.working_pixel(q);
        timings["reciprocal_nn_s"] = seconds_since(t_nn);
        r.summary["descriptor_matches"] = m->query.size();
        mo.given_matches = std::move(m);
      }
      const auto t_match = Clock::now();
      // The true camera of the matched pixels, for the check only (one of another size is some
      // other image's, and is left out).
      std::optional<camera::PinholeCamera> truth_working;
      if (truth_camera && truth_camera->width == query.cols && truth_camera->height == query.rows) {
        truth_working = *truth_camera;
        truth_working->K = w.working_from_full() * truth_camera->K;
        truth_working->width = w.image.cols;
        truth_working->height = w.image.rows;
      }
      mo.focal_prior_px *= w.sx;  // a focal prior is the full-size image's
      match::PnpResult pr =
          match::estimate_pnp_unknown_focal(w.image, prepared, mo, truth_working ? &*truth_working : nullptr);
      if (w.scaled()) {
        r.summary["matching_size"] = {w.image.cols, w.image.rows};
        if (pr.ok) {  // the camera of the full-size image: K maps to full-size pixels
          pr.camera.K = w.full_from_working() * pr.camera.K;
          pr.camera.width = query.cols;
          pr.camera.height = query.rows;
          pr.reprojection_px /= w.sx;
        }
      }
      // The true camera's check is the benchmark's, not the method's: its time is kept apart.
      const double check_s = pr.true_camera ? pr.true_camera->seconds : 0;
      excluded_s += check_s;
      timings["matching_pnp_s"] = seconds_since(t_match) - check_s;
      if (pr.true_camera) timings["true_camera_check_s"] = check_s;
      for (const auto& [stage, seconds] : pr.stage_seconds) timings["pnp_" + stage] = seconds;  // its parts
      describe_matching(o.match, r.summary);
      if (o.method == "mast3r-pnp")  // the detector then finds only the renderings' check matches
        r.summary["seed_matches"] = "reciprocal nearest neighbours of the backbone's descriptors";
      r.summary["keypoints"] = {pr.query_keypoints, pr.ref_keypoints};
      r.summary["matches"] = pr.matches;
      r.summary["lifted"] = pr.lifted;
      r.summary["guided_matches"] = pr.guided_matches;
      r.summary["rendered_matches"] = pr.rendered_matches;
      r.summary["decoy_matches"] = pr.decoy_matches;
      r.summary["render_support"] = pr.render_support;
      r.summary["inlier_hull_fraction"] = pr.inlier_hull_fraction;
      r.summary["inliers"] = pr.inliers;
      r.summary["search_round"] = pr.search_round;
      r.summary["renderings"] = pr.renderings;
      if (mo.budget_s > 0) {
        r.summary["budget_s"] = mo.budget_s;
        r.summary["stopped_at_budget"] = pr.stopped_at_budget;
      }
      if (const auto& t = pr.true_camera) {
        nlohmann::json j = {{"global_inliers", t->global_inliers},   {"guided_matches", t->guided_matches},
                            {"guided_chance", t->guided_chance},     {"render_support", t->render_support},
                            {"render_chance", t->render_chance},     {"passes_render_test", t->passes_render_test}};
        if (pr.ok) j["found_offset_m"] = t->found_offset_m;
        r.summary["pnp_true_camera"] = j;
      }
      if (!pr.ok) throw Error(pr.failure);
      r.summary["focal_px"] = pr.camera.K(0, 0);
      r.summary["reprojection_px"] = pr.reprojection_px;
      std::vector<double> pose(pr.camera.cam2world.data(), pr.camera.cam2world.data() + 16);
      r.summary["cam2world_colmajor"] = pose;
      const auto t1 = Clock::now();
      r.latlon = match::raycast_onto_reference(pr.camera, surface);
      timings["raycast_s"] = seconds_since(t1);
    } else if (o.method == "homography") {
      const WorkingQuery w = working_query(query, o.match.max_side);
      const match::Features& ref_features = prepared.features(o.match);
      timings["reference_features_s"] = seconds_since(t0);  // ~0 when an earlier query against the reference made them
      match::HomographyResult h = match::estimate_homography(w.image, ref_features, o.match);
      timings["matching_s"] = seconds_since(t0);
      for (const auto& [stage, seconds] : h.stage_seconds) timings["homography_" + stage] = seconds;  // its parts
      if (w.scaled()) {  // H of the full-size pixels: first to the working pixels
        r.summary["matching_size"] = {w.image.cols, w.image.rows};
        h.H = h.H * w.working_from_full_cv();
      }
      describe_matching(o.match, r.summary);
      if (r.summary.contains("query_rotations_deg")) r.summary["query_rotation_kept_deg"] = h.query_rotation_deg;
      r.summary["keypoints"] = {h.query_keypoints, h.ref_keypoints};
      r.summary["matches"] = h.matches;
      r.summary["inliers"] = h.inliers;
      if (!h.ok) throw Error(h.failure);
      std::vector<double> H(9);
      for (int i = 0; i < 9; ++i) H[size_t(i)] = h.H.val[i];
      r.summary["homography_rowmajor"] = H;
      const auto t1 = Clock::now();
      r.latlon = match::transfer_by_homography(h.H, query.cols, query.rows, ref);
      timings["transfer_s"] = seconds_since(t1);
      const auto t2 = Clock::now();
      add_query_camera(r.latlon, ref.earth, r.summary);
      timings["camera_fit_s"] = seconds_since(t2);
    } else {
      if (truth && (truth->cols() != query.cols || truth->rows() != query.rows))
        throw Error("the query's ground truth is " + std::to_string(truth->cols()) + "x" + std::to_string(truth->rows()) +
                    " but the image is " + std::to_string(query.cols) + "x" + std::to_string(query.rows));
      recon::PointMaps p;
      if (!o.pointmaps.empty()) {
        r.summary["backbone"] = "file:" + o.pointmaps;
        p = recon::read_pointmaps(o.pointmaps);
        if (p.query_width != query.cols || p.query_height != query.rows)
          throw Error(o.pointmaps + ": query point map is " + std::to_string(p.query_width) + "x" +
                      std::to_string(p.query_height) + " but the query image is " + std::to_string(query.cols) + "x" +
                      std::to_string(query.rows));
      } else {
        const std::shared_ptr<const recon::Backbone> backbone = backbone_of(o);
        r.summary["backbone"] = backbone->name();
        p = backbone->predict({query, &ref, truth, truth_camera});
      }
      timings["backbone_s"] = seconds_since(t0);
      const auto t1 = Clock::now();
      const recon::Transfer t = o.method == "pointmap" ? recon::transfer_by_projection(p, ref, o.min_conf)
                                                       : recon::transfer_geo_anchored(p, ref, o.min_conf);
      timings["recon_transfer_s"] = seconds_since(t1);
      r.summary["model"] = t.model;
      r.summary["reference_inliers"] = t.ref_inliers;
      if (o.method == "pointmap" && !ref.grid) r.summary["reference_focal_px"] = t.focal_px;  // K_r from X^{r,r}
      if (o.method == "pointmap-anchored") {
        std::vector<double> R(t.anchor.R.data(), t.anchor.R.data() + 9);
        r.summary["anchor"] = {{"scale", t.anchor.scale}, {"R_colmajor", R},
                               {"t", {t.anchor.t.x(), t.anchor.t.y(), t.anchor.t.z()}}};
      }
      r.latlon = t.latlon;
      if (!p.query_self_points.empty()) {  // X^{q,q} given: the paper's query focal and relative pose
        const auto t_pose = Clock::now();
        try {  // extras: a bad X^{q,q} is reported, the registration stands
          const recon::FocalEstimate fq = recon::focal_of_query(p, o.min_conf);
          const recon::Similarity rel = recon::relative_pose(p, o.min_conf);
          std::vector<double> R(rel.R.data(), rel.R.data() + 9);
          r.summary["pointmap_query_focal_px"] = fq.focal;
          r.summary["relative_pose"] = {{"scale", rel.scale}, {"R_colmajor", R}, {"t", {rel.t.x(), rel.t.y(), rel.t.z()}},
                                        {"frames", "query camera -> predicted reference frame"}};
        } catch (const Error& e) {
          r.summary["relative_pose_failure"] = std::string("X^{q,q} (query_self_pts3d): ") + e.what();
        }
        timings["focal_relative_pose_s"] = seconds_since(t_pose);
      }
      const auto t2 = Clock::now();
      add_query_camera(r.latlon, ref.earth, r.summary);
      timings["camera_fit_s"] = seconds_since(t2);
    }
    summarise_pixels(r);
    r.ok = true;
  } catch (const Error& e) {
    r.failure = e.what();
  } catch (const cv::Exception& e) {
    r.failure = std::string("OpenCV: ") + e.what();
  }
  r.summary["ok"] = r.ok;
  if (!r.ok) r.summary["failure"] = r.failure;
  timings["total_s"] = seconds_since(t0) - excluded_s;
  r.summary["timings"] = timings;
  return r;
}

std::string backbone_spec(const std::string& backbone, const std::string& weights, const std::string& device) {
  if (backbone != "mast3r") {
    if (!weights.empty()) fail("--weights is for --backbone mast3r (a TorchScript file goes in --backbone torchscript:FILE)");
    if (backbone.rfind("torchscript:", 0) == 0 && device != "cpu") return backbone + ",device=" + device;
    return backbone;
  }
  if (weights.empty()) fail("--backbone mast3r needs --weights W.safetensors (or W.pth)");
  return "mast3r:weights=" + weights + ",device=" + device;
}

void leave_out_transparent(RegisterResult& r, const cv::Mat& opaque, const geo::EarthModel& earth) {
  if (!r.ok || opaque.empty()) return;
  if (opaque.cols != r.latlon.cols() || opaque.rows != r.latlon.rows())
    throw Error("the query's alpha band is not the size of its lat/lon map");
  size_t left_out = 0;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int v = 0; v < opaque.rows; ++v)
    for (int u = 0; u < opaque.cols; ++u)
      if (!opaque.at<uint8_t>(v, u) && r.latlon.valid(v, u)) {
        r.latlon.valid(v, u) = 0;
        r.latlon.lat(v, u) = r.latlon.lon(v, u) = nan;
        if (!r.latlon.alt.data.empty()) r.latlon.alt(v, u) = nan;
        ++left_out;
      }
  if (!left_out) return;
  r.summary["query_transparent_pixels"] = left_out;
  if (r.summary.contains("camera_fit")) {  // fitted to the lat/lon: again, to what is left
    for (const char* k : {"focal_px", "cam2world_colmajor", "camera_fit"}) r.summary.erase(k);
    add_query_camera(r.latlon, earth, r.summary);
  }
  try {
    summarise_pixels(r);
  } catch (const Error& e) {
    r.ok = false;
    r.failure = std::string(e.what()) + " where the query's alpha band shows pixels";
    r.summary["ok"] = false;
    r.summary["failure"] = r.failure;
  }
}

}  // namespace skyreg::pipeline
