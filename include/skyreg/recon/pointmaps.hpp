#pragma once
// Point maps as a MASt3R-style backbone predicts them, and what the paper builds on them:
// warp x_q' = proj(K_r X^{q,r}(x_q)) and the geodetic transfer from the reference, plus the
// geo-anchored variant (a similarity from the predicted reference frame to ECEF).
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/recon/focal.hpp"
#include "skyreg/recon/procrustes.hpp"
#include "skyreg/recon/reference.hpp"

namespace skyreg::recon {

// Dense local descriptors of one image on a grid (MASt3R's local-feature head at the network's
// resolution): grid pixel (i, j) lies at image pixel (offset_x + i * step_x, offset_y + j * step_y).
struct DescriptorMap {
  int width = 0, height = 0, dim = 0;
  std::vector<float> values;  // (height, width, dim) row-major, unit length
  double step_x = 1, step_y = 1, offset_x = 0, offset_y = 0;
  bool empty() const { return values.empty(); }
  const float* at(int i, int j) const { return values.data() + (size_t(j) * width + i) * dim; }
};

struct PointMaps {  // both in the reference view's camera frame; NaN where a pixel has no point
  int query_width = 0, query_height = 0, ref_width = 0, ref_height = 0;
  std::vector<Eigen::Vector3f> query_points;  // X^{q,r}
  std::vector<Eigen::Vector3f> ref_points;    // X^{r,r}
  std::vector<float> query_conf, ref_conf;    // confidences (>= 1 in MASt3R; 0 = unusable)
  // Optional: X^{q,q}, the query in its own camera frame (the pass on (query, reference)), from
  // which the paper takes the query focal and, by Procrustes onto X^{q,r}, the relative pose.
  std::vector<Eigen::Vector3f> query_self_points;
  std::vector<float> query_self_conf;
  // Optional: dense descriptors of both images (MASt3R's, or the oracle's), for mast3r-pnp.
  DescriptorMap query_desc, ref_desc;
};

struct Transfer {
  io::LatLonMap latlon;  // per query pixel; alt from the reference
  std::string model;     // "pinhole f=...", "orthographic s=...", "anchored s=..."
  double focal_px = 0;   // estimated reference focal (pinhole path)
  Similarity anchor;     // reference frame -> ECEF (anchored path)
  size_t valid = 0, ref_inliers = 0;
};

// The paper's path: K_r from X^{r,r} (robust focal, principal point at the centre); for an
// orthographic tile also u = s x + a, v = s y + b, and the model that reproduces the reference's own
// pixel grid better is used. Query pixels land at
// x_q' and take the reference's ECEF there (bilinear), then lat/lon; pixels off the reference, behind
// it, or below `min_conf` are invalid.
Transfer transfer_by_projection(const PointMaps& p, const GeoReference& ref, double min_conf = 0.0);
// Geo-anchored (ours): a robust similarity from X^{r,r} to the reference's known ECEF points, applied
// to X^{q,r}. Needs no reference intrinsics, and is exact for orthographic tiles.
Transfer transfer_geo_anchored(const PointMaps& p, const GeoReference& ref, double min_conf = 0.0);

// The paper's relative pose P^{q->r} (Sec. 3.2): the similarity taking X^{q,q} onto X^{q,r}, by
// weighted Umeyama (weights: the product of the two confidences) on up to ~20k pixels of a regular
// subset; it maps the query camera's frame into the reference's (its translation is the query
// camera's centre there). Pixels below `min_conf` in either map are left out. Throws with fewer than
// 3 pixels usable in both.
Similarity relative_pose(const PointMaps& p, double min_conf = 0.0);
// The paper's query focal f_q: the robust focal of X^{q,q} (principal point at the centre, weighted
// by its confidences, pixels below `min_conf` left out). Throws when X^{q,q} is absent or has no
// usable point.
FocalEstimate focal_of_query(const PointMaps& p, double min_conf = 0.0);

// Point maps computed elsewhere (e.g. by the official Python MASt3R run on (reference, query)):
// an NPZ or safetensors file with ref_pts3d (Hr,Wr,3) and query_pts3d (Hq,Wq,3) in the reference
// camera frame, optional ref_conf / query_conf; or MASt3R's own output names view1.pts3d (the
// reference) and view2.pts3d_in_other_view (the query), with view1.conf / view2.conf. A leading
// batch dimension of 1 is accepted. Optional query_self_pts3d (Hq,Wq,3) and query_self_conf: X^{q,q}.
PointMaps read_pointmaps(const std::string& path);

// The frame both point maps are expressed in (the oracle's, and the training targets'): the
// reference camera's for a perspective reference; for an orthographic tile a nadir frame 1000 m
// above the tile centre (x east, y south, z down), in which the tile is an orthographic image.
struct ReferenceFrame {
  Eigen::Matrix3d R;  // frame -> ECEF rotation
  Eigen::Vector3d o;  // frame origin in ECEF
  Eigen::Vector3f to_frame(const Eigen::Vector3d& ecef) const { return (R.transpose() * (ecef - o)).cast<float>(); }
};
ReferenceFrame reference_frame(const GeoReference& ref);

// Where a backbone gets its input; the query's ground truth is only for the oracle backbones.
struct BackboneInput {
  cv::Mat query_bgr;
  const GeoReference* reference = nullptr;
  const io::LatLonMap* query_truth = nullptr;  // lat/lon/alt per query pixel
  const camera::PinholeCamera* query_camera = nullptr;  // the true one, if known: the oracle's X^{q,q}
};

class Backbone {
 public:
  virtual ~Backbone() = default;
  virtual std::string name() const = 0;
  virtual PointMaps predict(const BackboneInput& in) const = 0;
};

// Backbones defined in other modules (the libtorch network of the model module) register a factory
// under their name; make_backbone("name:options") hands "options" to it. Registering twice replaces.
using BackboneFactory = std::function<std::unique_ptr<Backbone>(const std::string& options)>;
void register_backbone(const std::string& name, BackboneFactory factory);

// "oracle": exact point maps from ground truth. "oracle-desc[:noise=0.2,dim=32,side=512,seed=1]": the
// oracle's point maps plus descriptors that encode each pixel's true 3D point (random Fourier features
// of its ECEF position, wavelengths 2-200 m, Gaussian noise of `noise` per component, unit length) on
// a grid of long side `side`, as a descriptor head would give them. "noisy[:key=value,...]": the oracle plus seeded errors,
// keys scale (global factor), rot_deg (rotation of the query's points about the reference camera),
// depth (relative per-pixel depth noise), outliers (share of query points replaced), seed.
std::unique_ptr<Backbone> make_backbone(const std::string& spec);

}  // namespace skyreg::recon
