#pragma once
// One drone image against one geodetic reference, by any method (the files `register` writes:
// outputs.hpp).
#include <memory>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/match/homography.hpp"
#include "skyreg/match/prepared_reference.hpp"
#include "skyreg/recon/pointmaps.hpp"
#include "skyreg/recon/reference.hpp"

namespace skyreg::pipeline {

// pointmap: the paper's warp (estimated reference intrinsics); pointmap-anchored: the geo-anchored
// variant; homography: feature matching + planar homography; pnp-dem: matches lifted to 3D on the
// reference surface, PnP with unknown focal, ray casting; center: the reference centre everywhere.
const std::vector<std::string>& method_names();
// Whether a method needs the reference's heights (a DSM or flat ground): all but homography and center.
bool needs_heights(const std::string& method);
// Whether a method takes point maps from a backbone (or a --pointmaps file): pointmap,
// pointmap-anchored, mast3r-pnp.
bool uses_backbone(const std::string& method);

struct RegisterOptions {
  std::string method = "pointmap";
  std::string backbone = "oracle";  // for the point-map methods
  match::MatchOptions match;        // for homography
  double min_conf = 0.0;
  std::string pointmaps;            // a point-map file computed elsewhere, instead of the backbone
  std::shared_ptr<const recon::Backbone> backbone_instance;  // made once and reused (bench); else from `backbone`
};

// The backbone spec of the CLI options: "mast3r" with --weights/--device becomes
// "mast3r:weights=W,device=D"; any other spec is returned as it is.
std::string backbone_spec(const std::string& backbone, const std::string& weights, const std::string& device);

struct RegisterResult {
  bool ok = false;
  std::string failure;
  io::LatLonMap latlon;
  nlohmann::json summary;  // method, timings per stage, model, inliers, image-level median GPS, ...
};

// Throws skyreg::Error, naming the CLI option, for a value no registration can use (a negative
// --min-conf or --match-max-side, --max-features outside 1-1000000, a --ratio outside (0, 1]).
void check_options(const RegisterOptions& o);

// Never throws for a registration that does not work out (ok = false, failure says why); throws
// skyreg::Error for bad options. `truth` (and the true camera, for X^{q,q}) feed the oracle
// backbones; the true camera also feeds pnp-dem's check of it (summary.json `pnp_true_camera`),
// which changes no result.
RegisterResult register_query(const cv::Mat& query_bgr, const recon::GeoReference& ref, const io::LatLonMap* truth,
                              const RegisterOptions& o, const camera::PinholeCamera* truth_camera = nullptr);
// Leaves out the query pixels its image does not show (`opaque` 0: an alpha band's transparent
// border, as undistorted photos have): invalid, NaN, and valid_pixels, median_gps and a camera
// fitted to the lat/lon (camera_fit) of the rest; summary query_transparent_pixels says how many.
// A registration left with no pixel fails.
void leave_out_transparent(RegisterResult& r, const cv::Mat& opaque, const geo::EarthModel& earth);
// The same against a reference whose features and surface are made once for all its queries (bench).
RegisterResult register_query(const cv::Mat& query_bgr, const match::PreparedReference& ref,
                              const io::LatLonMap* truth, const RegisterOptions& o,
                              const camera::PinholeCamera* truth_camera = nullptr);


}  // namespace skyreg::pipeline
