#include "skyreg/recon/pointmaps.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <filesystem>
#include <map>
#include <cmath>
#include <random>
#include <functional>
#include <optional>
#include <sstream>

#include "skyreg/core/error.hpp"
#include "skyreg/geo/enu.hpp"
#include "skyreg/io/npz.hpp"
#include "skyreg/io/safetensors.hpp"
#include "skyreg/recon/focal.hpp"

namespace skyreg::recon {

namespace {
bool finite3(const Eigen::Vector3f& p) { return std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z()); }

void check_sizes(const PointMaps& p, const GeoReference& ref) {
  if (p.ref_width != ref.width() || p.ref_height != ref.height())
    fail("point maps are for a " + std::to_string(p.ref_width) + "x" + std::to_string(p.ref_height) +
         " reference, but the reference is " + std::to_string(ref.width()) + "x" + std::to_string(ref.height()));
  if (p.query_points.size() != size_t(p.query_width) * p.query_height ||
      p.ref_points.size() != size_t(p.ref_width) * p.ref_height)
    fail("point maps do not match their stated sizes");
}

float conf_at(const std::vector<float>& c, size_t i) { return c.empty() ? 1.0f : c[i]; }


void set_from_ecef(io::LatLonMap& m, size_t i, const Eigen::Vector3d& x, const geo::EarthModel& e) {
  const geo::Geodetic g = e.to_geodetic(x);
  m.lat.data[i] = g.lat_deg;
  m.lon.data[i] = g.lon_deg;
  m.alt.data[i] = g.alt_m;
  m.valid.data[i] = 1;
}

// A point map's floats as PointMapView reads them (x, y, z per pixel): Eigen's fixed 3-vectors are
// three packed floats, so no copy is needed.
static_assert(sizeof(Eigen::Vector3f) == 3 * sizeof(float), "Eigen::Vector3f must be three packed floats");
const float* xyz_of(const std::vector<Eigen::Vector3f>& points) { return points.empty() ? nullptr : points[0].data(); }

double median_of(std::vector<double> v) {
  const size_t k = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + long(k), v.end());
  return v[k];
}
}  // namespace

Transfer transfer_by_projection(const PointMaps& p, const GeoReference& ref, double min_conf) {
  check_sizes(p, ref);
  Transfer t;
  t.latlon = io::LatLonMap::unknown(p.query_width, p.query_height);
  const double cx = ref.width() / 2.0, cy = ref.height() / 2.0;
  // A perspective view does not see everything the query sees: a query point further along its ray
  // than the reference's own surface there is hidden (behind a roof, say) and would take the roof's
  // lat/lon; across a depth edge, blending the near and far sides' lat/lon gives a place on neither.
  // Depths are the point maps' own z (the reference camera's axis, in the network's units), so the
  // tolerance is relative.
  constexpr double kDepthTolerance = 0.02;
  const auto visible_sample = [&](const Eigen::Vector3f& X, double u, double v, size_t i) {
    const int W = p.ref_width, H = p.ref_height;
    if (!(u >= 0 && v >= 0 && u <= W - 1 && v <= H - 1)) return false;
    const int u0 = std::max(0, std::min(int(u), W - 2)), v0 = std::max(0, std::min(int(v), H - 2));
    double z_lo = INFINITY, z_hi = -INFINITY, best = INFINITY;
    int bu = -1, bv = -1;
    for (int dv = 0; dv <= 1; ++dv)
      for (int du = 0; du <= 1; ++du) {
        const int uu = std::min(u0 + du, W - 1), vv = std::min(v0 + dv, H - 1);
        const Eigen::Vector3f& R = p.ref_points[size_t(vv) * size_t(W) + size_t(uu)];
        if (!finite3(R) || !(R.z() > 0) || !ref.valid(vv, uu)) return false;  // as the bilinear sample needs
        z_lo = std::min(z_lo, double(R.z()));
        z_hi = std::max(z_hi, double(R.z()));
        const double gap = std::abs(double(X.z()) - R.z());
        if (gap < best) {
          best = gap;
          bu = uu;
          bv = vv;
        }
      }
    const double zq = X.z();
    if (z_hi <= z_lo * (1 + kDepthTolerance)) {  // one surface: hidden if behind it, else the bilinear sample
      if (zq > z_hi * (1 + kDepthTolerance)) return false;
      return ref.geodetic_at(u, v, t.latlon.lat.data[i], t.latlon.lon.data[i], t.latlon.alt.data[i]);
    }
    // A depth edge: the side at the query point's depth, if it is on one; hidden if behind the nearer.
    const double zb = p.ref_points[size_t(bv) * size_t(W) + size_t(bu)].z();
    if (best > kDepthTolerance * zb) {
      if (zq > zb) return false;
    }
    t.latlon.lat.data[i] = ref.geodetic.lat(bv, bu);
    t.latlon.lon.data[i] = ref.geodetic.lon(bv, bu);
    t.latlon.alt.data[i] = ref.geodetic.alt(bv, bu);
    return true;
  };
  // The per-pixel warp, inlined for each model (a std::function here cost a third of the path).
  auto warp_all = [&](auto project, bool perspective) {
    for (size_t i = 0; i < p.query_points.size(); ++i) {
      const Eigen::Vector3f& X = p.query_points[i];
      if (!finite3(X) || conf_at(p.query_conf, i) < min_conf) continue;
      double u, v;
      if (!project(X, u, v)) continue;
      if (perspective ? !visible_sample(X, u, v, i)
                      : !ref.geodetic_at(u, v, t.latlon.lat.data[i], t.latlon.lon.data[i], t.latlon.alt.data[i]))
        continue;
      t.latlon.valid.data[i] = 1;
      ++t.valid;
    }
  };
  // The reference's own model from X^{r,r}: a pinhole with estimated focal (the paper's K_r), and for
  // orthographic tiles also an affine map of x, y onto the pixels; whichever reproduces the reference's pixel grid
  // better is used (an exact nadir point map is orthographic, a network's tile reconstruction may not be).
  std::vector<float> conf(p.ref_points.size());
  for (size_t i = 0; i < p.ref_points.size(); ++i) conf[i] = conf_at(p.ref_conf, i) >= min_conf ? 1.0f : 0.0f;
  FocalEstimate f;
  bool have_pinhole = true;
  try {
    f = focal_robust({p.ref_width, p.ref_height, xyz_of(p.ref_points), conf.data()}, {cx, cy});
  } catch (const Error&) {
    if (!ref.grid) throw;
    have_pinhole = false;  // e.g. a nadir frame whose points all sit at z < 0 for no pinhole
  }
  // Orthographic: [u v] = M [x y] + t, an affine map rather than one scale, so that a grid turned
  // against the frame (a projected CRS's meridian convergence) or with pixels that are not square in
  // it (a projected grid's lat/lon put on the SkyReg sphere: 0.4% at 42 degrees) is reproduced.
  Eigen::Matrix<double, 2, 3> ortho = Eigen::Matrix<double, 2, 3>::Zero();  // rows: u, v over (x, y, 1)
  double ortho_residual = INFINITY;
  size_t ortho_inliers = 0;
  if (ref.grid) {
    std::vector<const Eigen::Vector3f*> pts;
    std::vector<Eigen::Vector2d> px;
    for (int v = 0; v < p.ref_height; v += 2)
      for (int u = 0; u < p.ref_width; u += 2) {
        const size_t i = size_t(v) * p.ref_width + u;
        if (!finite3(p.ref_points[i]) || conf_at(p.ref_conf, i) < min_conf) continue;
        pts.push_back(&p.ref_points[i]);
        px.emplace_back(u, v);
      }
    if (pts.size() >= 10) {
      // Linear least squares for both rows, then once more on the points within 3 robust sigmas.
      std::vector<uint8_t> keep(pts.size(), 1);
      std::vector<double> res(pts.size());
      for (int round = 0; round < 2; ++round) {
        Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
        Eigen::Vector3d yu = Eigen::Vector3d::Zero(), yv = Eigen::Vector3d::Zero();
        for (size_t k = 0; k < pts.size(); ++k) {
          if (!keep[k]) continue;
          const Eigen::Vector3d r((*pts[k]).x(), (*pts[k]).y(), 1);
          A += r * r.transpose();
          yu += r * px[k].x();
          yv += r * px[k].y();
        }
        const auto ldlt = A.ldlt();
        ortho.row(0) = ldlt.solve(yu).transpose();
        ortho.row(1) = ldlt.solve(yv).transpose();
        for (size_t k = 0; k < pts.size(); ++k) {
          const Eigen::Vector2d m = ortho * Eigen::Vector3d((*pts[k]).x(), (*pts[k]).y(), 1);
          res[k] = (m - px[k]).norm();
        }
        const double cut = 3 * 1.4826 * median_of(res) + 0.5;
        for (size_t k = 0; k < pts.size(); ++k) keep[k] = res[k] <= cut;
      }
      std::vector<double> kept;
      for (size_t k = 0; k < pts.size(); ++k)
        if (keep[k]) kept.push_back(res[k]);
      ortho_inliers = kept.size();
      if (!kept.empty() && ortho.allFinite()) ortho_residual = median_of(kept);
    }
  }
  if (!have_pinhole && !std::isfinite(ortho_residual)) fail("too few reference points to fit the reference's camera");
  char buf[128];
  if (have_pinhole && !(ortho_residual < f.residual_px)) {
    t.focal_px = f.focal;
    t.ref_inliers = f.inliers;
    std::snprintf(buf, sizeof buf, "pinhole f=%.2f px (median residual %.2f px)", f.focal, f.residual_px);
    t.model = buf;
    warp_all(
        [fo = f.focal, cx, cy](const Eigen::Vector3f& X, double& u, double& v) {
          if (!(X.z() > 0)) return false;
          u = fo * X.x() / X.z() + cx;
          v = fo * X.y() / X.z() + cy;
          return true;
        },
        /*perspective=*/!ref.grid);
  } else {
    t.ref_inliers = ortho_inliers;
    const double scale = std::sqrt(std::abs(ortho.leftCols<2>().determinant()));
    std::snprintf(buf, sizeof buf, "orthographic %.4f px/unit (median residual %.2f px)", scale, ortho_residual);
    t.model = buf;
    warp_all(
        [m = ortho](const Eigen::Vector3f& X, double& u, double& v) {
          u = m(0, 0) * X.x() + m(0, 1) * X.y() + m(0, 2);
          v = m(1, 0) * X.x() + m(1, 1) * X.y() + m(1, 2);
          return true;
        },
        /*perspective=*/false);
  }
  return t;
}

Transfer transfer_geo_anchored(const PointMaps& p, const GeoReference& ref, double min_conf) {
  check_sizes(p, ref);
  std::vector<Eigen::Vector3d> src, dst;
  std::vector<double> w;
  const int step = std::max(1, int(std::sqrt(double(p.ref_points.size()) / 20000.0)));  // ~20k correspondences
  for (int v = 0; v < p.ref_height; v += step)
    for (int u = 0; u < p.ref_width; u += step) {
      const size_t i = size_t(v) * p.ref_width + u;
      if (!ref.valid(v, u) || !finite3(p.ref_points[i]) || conf_at(p.ref_conf, i) < min_conf) continue;
      src.push_back(p.ref_points[i].cast<double>());
      dst.push_back(ref.ecef(v, u));
      w.push_back(conf_at(p.ref_conf, i));
    }
  if (src.size() < 10) fail("too few reference pixels with both a predicted and a known point to anchor");
  // Centre the ECEF side first: similarity fits in ~6e6 m coordinates lose digits for nothing.
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const auto& d : dst) c += d;
  c /= double(dst.size());
  for (auto& d : dst) d -= c;
  RobustSimilarity rs = umeyama_robust(src, dst, w);
  rs.sim.t += c;
  Transfer t;
  t.anchor = rs.sim;
  t.ref_inliers = size_t(std::count(rs.inlier.begin(), rs.inlier.end(), 1));
  char buf[96];
  std::snprintf(buf, sizeof buf, "anchored scale=%.5g rms=%.3f m", rs.sim.scale, rs.inlier_rms);
  t.model = buf;
  t.latlon = io::LatLonMap::unknown(p.query_width, p.query_height);
  for (size_t i = 0; i < p.query_points.size(); ++i) {
    const Eigen::Vector3f& X = p.query_points[i];
    if (!finite3(X) || conf_at(p.query_conf, i) < min_conf) continue;
    set_from_ecef(t.latlon, i, rs.sim.apply(X.cast<double>()), ref.earth);
    ++t.valid;
  }
  return t;
}

PointMaps read_pointmaps(const std::string& path) {
  std::map<std::string, io::NdArray> a;
  if (std::filesystem::path(path).extension() == ".safetensors") {
    io::SafetensorsReader r(path);
    for (const auto& k : r.keys()) a.emplace(k, r.read(k));
  } else {
    a = io::read_npz(path);
  }
  auto pick = [&](std::initializer_list<const char*> names) -> const io::NdArray* {
    for (const char* n : names)
      if (auto it = a.find(n); it != a.end()) return &it->second;
    return nullptr;
  };
  const io::NdArray* rp = pick({"ref_pts3d", "view1.pts3d"});
  const io::NdArray* qp = pick({"query_pts3d", "view2.pts3d_in_other_view"});
  if (!rp || !qp)
    fail(path, "needs ref_pts3d + query_pts3d, or view1.pts3d + view2.pts3d_in_other_view (MASt3R run on reference, query)");
  PointMaps p;
  auto points = [&](const io::NdArray& x, const char* what, int& w, int& h) {
    std::vector<int64_t> s = x.shape;
    if (s.size() == 4 && s[0] == 1) s.erase(s.begin());
    if (s.size() != 3 || s[2] != 3) fail(path, std::string(what) + " must be (H, W, 3), got " + x.shape_string());
    h = int(s[0]);
    w = int(s[1]);
    const std::vector<float> v = x.to_f32();
    std::vector<Eigen::Vector3f> out(v.size() / 3);
    for (size_t i = 0; i < out.size(); ++i) out[i] = {v[3 * i], v[3 * i + 1], v[3 * i + 2]};
    return out;
  };
  p.ref_points = points(*rp, "reference points", p.ref_width, p.ref_height);
  p.query_points = points(*qp, "query points", p.query_width, p.query_height);
  auto conf = [&](std::initializer_list<const char*> names, size_t n, const char* what) {
    const io::NdArray* c = pick(names);
    if (!c) return std::vector<float>();
    if (c->numel() != n) fail(path, std::string(what) + " confidence does not match its points");
    return c->to_f32();
  };
  p.ref_conf = conf({"ref_conf", "view1.conf"}, p.ref_points.size(), "reference");
  p.query_conf = conf({"query_conf", "view2.conf"}, p.query_points.size(), "query");
  if (const io::NdArray* sp = pick({"query_self_pts3d"})) {
    int w = 0, h = 0;
    p.query_self_points = points(*sp, "query_self_pts3d", w, h);
    if (w != p.query_width || h != p.query_height)
      fail(path, "query_self_pts3d is " + std::to_string(w) + "x" + std::to_string(h) + " but query_pts3d is " +
                     std::to_string(p.query_width) + "x" + std::to_string(p.query_height));
    p.query_self_conf = conf({"query_self_conf"}, p.query_self_points.size(), "query_self");
  }
  return p;
}

FocalEstimate focal_of_query(const PointMaps& p, double min_conf) {
  if (p.query_self_points.size() != size_t(p.query_width) * size_t(p.query_height))
    fail("query focal: no X^{q,q} of the query's size");
  std::vector<float> conf(p.query_self_points.size());  // 0: not used
  for (size_t i = 0; i < conf.size(); ++i) {
    const float c = conf_at(p.query_self_conf, i);
    conf[i] = c >= min_conf ? c : 0.0f;
  }
  return focal_robust({p.query_width, p.query_height, xyz_of(p.query_self_points), conf.data()},
                      {p.query_width / 2.0, p.query_height / 2.0});
}

Similarity relative_pose(const PointMaps& p, double min_conf) {
  if (p.query_self_points.size() != p.query_points.size())
    fail("relative pose: X^{q,q} and X^{q,r} differ in size");
  std::vector<Eigen::Vector3d> src, dst;
  std::vector<double> w;
  const size_t n = p.query_points.size(), stride = std::max<size_t>(1, n / 20000);  // ~20k, as the focal fit
  for (size_t i = 0; i < n; i += stride) {
    const double cs = conf_at(p.query_self_conf, i), cr = conf_at(p.query_conf, i), c = cs * cr;
    if (!finite3(p.query_self_points[i]) || !finite3(p.query_points[i]) || !(c > 0) || cs < min_conf || cr < min_conf)
      continue;
    src.push_back(p.query_self_points[i].cast<double>());
    dst.push_back(p.query_points[i].cast<double>());
    w.push_back(c);
  }
  if (src.size() < 3) fail("relative pose: fewer than 3 query pixels have a point in both frames");
  return umeyama(src, dst, w);
}

ReferenceFrame reference_frame(const GeoReference& ref) {
  ReferenceFrame f;
  if (ref.camera) {
    f.R = ref.camera->rotation();
    f.o = ref.camera->center();
    return f;
  }
  const int cu = ref.width() / 2, cv = ref.height() / 2;
  Eigen::Vector3d centre = ref.ecef(cv, cu);
  if (!ref.valid(cv, cu)) centre = ref.ecef_at(0, 0).value_or(Eigen::Vector3d(ref.earth.equatorial_radius_m(), 0, 0));
  const geo::Geodetic g = ref.earth.to_geodetic(centre);
  const geo::EnuFrame enu({g.lat_deg, g.lon_deg, g.alt_m + 1000}, ref.earth);
  // The grid's columns run east on a lat/lon grid; on a projected one they are turned by the
  // meridian convergence (half a degree at 0.7 degrees from a UTM zone's central meridian: 2 m at
  // the edge of a 500 m tile), measured here from the lat/lon of the centre's neighbours.
  double theta = 0;  // the column direction's angle from east, counter-clockwise
  if (ref.grid && ref.grid_to_lonlat) {
    std::vector<double> x(2), y(2);
    for (int k = 0; k < 2; ++k) {
      const cv::Point2d p = ref.grid->pixel_center_to_crs(cu + (k ? 1 : -1), cv);
      x[size_t(k)] = p.x;
      y[size_t(k)] = p.y;
    }
    ref.grid_to_lonlat->forward(2, x.data(), y.data(), nullptr);
    const Eigen::Vector3d a = enu.ecef_to_enu(ref.earth.to_ecef({y[0], x[0], g.alt_m})),
                          b = enu.ecef_to_enu(ref.earth.to_ecef({y[1], x[1], g.alt_m}));
    if (std::isfinite(a.x()) && std::isfinite(b.x()) && (b - a).head<2>().norm() > 0)
      theta = std::atan2(b.y() - a.y(), b.x() - a.x());
  }
  const double c = std::cos(theta), s = std::sin(theta);
  Eigen::Matrix3d nadir;  // columns: the grid's column direction, its row direction, down, in ENU
  nadir << c, s, 0, s, -c, 0, 0, 0, -1;
  f.R = enu.enu_to_ecef_rotation() * nadir;
  f.o = enu.origin_ecef();
  return f;
}

namespace {

class OracleBackbone : public Backbone {
 public:
  std::string name() const override { return "oracle"; }
  PointMaps predict(const BackboneInput& in) const override {
    if (!in.reference) fail("the oracle backbone needs a reference");
    if (!in.query_truth) fail("the oracle backbone needs the query's ground truth (--query-npz)");
    const GeoReference& ref = *in.reference;
    const io::LatLonMap& q = *in.query_truth;
    const ReferenceFrame f = reference_frame(ref);
    PointMaps p;
    p.query_width = q.cols();
    p.query_height = q.rows();
    p.ref_width = ref.width();
    p.ref_height = ref.height();
    const Eigen::Vector3f nan3 = Eigen::Vector3f::Constant(std::nanf(""));
    p.query_points.assign(q.lat.size(), nan3);
    p.query_conf.assign(q.lat.size(), 0.0f);
    for (size_t i = 0; i < q.lat.size(); ++i) {
      if (!q.valid.data[i] || q.alt.empty()) continue;
      p.query_points[i] = f.to_frame(ref.earth.to_ecef({q.lat.data[i], q.lon.data[i], q.alt.data[i]}));
      p.query_conf[i] = 1.0f;
    }
    if (in.query_camera) {  // X^{q,q}: the same points in the true query camera's frame
      if (in.query_camera->width != p.query_width || in.query_camera->height != p.query_height)
        fail("the oracle backbone: the query camera is " + std::to_string(in.query_camera->width) + "x" +
             std::to_string(in.query_camera->height) + " but its ground truth " + std::to_string(p.query_width) + "x" +
             std::to_string(p.query_height));
      const Eigen::Matrix3d Rt = in.query_camera->rotation().transpose();
      const Eigen::Vector3d C = in.query_camera->center();
      p.query_self_points.assign(q.lat.size(), nan3);
      for (size_t i = 0; i < q.lat.size(); ++i)
        if (p.query_conf[i] > 0)
          p.query_self_points[i] = (Rt * (ref.earth.to_ecef({q.lat.data[i], q.lon.data[i], q.alt.data[i]}) - C)).cast<float>();
    }
    p.ref_points.assign(ref.ecef.size(), nan3);
    p.ref_conf.assign(ref.ecef.size(), 0.0f);
    for (size_t i = 0; i < ref.ecef.size(); ++i) {
      if (!ref.valid.data[i]) continue;
      p.ref_points[i] = f.to_frame(ref.ecef.data[i]);
      p.ref_conf[i] = 1.0f;
    }
    return p;
  }
};

struct DescriptorCode {
  double noise = 0.2, side = 512;
  int dim = 32;
  uint64_t seed = 1;
};

// The oracle's point maps plus descriptors that encode each pixel's true 3D point: random Fourier
// features of its position (a descriptor head's ideal, with noise), so that nearest neighbours in
// descriptor space are nearest in 3D. Pixels without a known point get pure noise.
class OracleDescriptorBackbone : public Backbone {
 public:
  explicit OracleDescriptorBackbone(DescriptorCode c) : c_(c) {
    std::mt19937_64 rng(c_.seed);
    std::normal_distribution<double> g(0, 1);
    std::uniform_real_distribution<double> u(0, 2 * M_PI);
    const int pairs = c_.dim / 2;
    for (int k = 0; k < pairs; ++k) {
      const double wavelength = 2.0 * std::pow(100.0, pairs > 1 ? double(k) / (pairs - 1) : 0.0);  // 2-200 m
      freq_.push_back(Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized() * (2 * M_PI / wavelength));
      phase_.push_back(u(rng));
    }
  }
  std::string name() const override {
    std::ostringstream s;
    s << "oracle-desc:noise=" << c_.noise << ",dim=" << c_.dim << ",side=" << c_.side << ",seed=" << c_.seed;
    return s.str();
  }
  PointMaps predict(const BackboneInput& in) const override {
    PointMaps p = OracleBackbone().predict(in);
    const GeoReference& ref = *in.reference;
    const Eigen::Vector3d origin = ref.ecef.data[ref.ecef.size() / 2].allFinite() ? ref.ecef.data[ref.ecef.size() / 2]
                                                                                   : Eigen::Vector3d::Zero();
    std::mt19937_64 rng(c_.seed * 7919 + 17);
    std::normal_distribution<float> g(0, 1);
    auto describe = [&](int W, int H, const std::function<std::optional<Eigen::Vector3d>(int, int)>& ecef_at) {
      DescriptorMap d;
      const double s = c_.side / std::max(W, H);
      d.width = std::max(1, int(std::lround(W * s)));
      d.height = std::max(1, int(std::lround(H * s)));
      d.dim = c_.dim;
      d.step_x = double(W) / d.width;
      d.step_y = double(H) / d.height;
      d.offset_x = 0.5 * d.step_x - 0.5;
      d.offset_y = 0.5 * d.step_y - 0.5;
      d.values.resize(size_t(d.width) * d.height * d.dim);
      for (int j = 0; j < d.height; ++j)
        for (int i = 0; i < d.width; ++i) {
          float* v = d.values.data() + (size_t(j) * d.width + i) * d.dim;
          const int u = std::clamp(int(std::lround(d.offset_x + i * d.step_x)), 0, W - 1);
          const int w = std::clamp(int(std::lround(d.offset_y + j * d.step_y)), 0, H - 1);
          const auto x = ecef_at(u, w);
          double norm = 0;
          for (int k = 0; k < d.dim; ++k) {
            float code = 0;
            if (x) {
              const double a = freq_[size_t(k / 2)].dot(*x - origin) + phase_[size_t(k / 2)];
              code = float((k % 2 ? std::sin(a) : std::cos(a)) / std::sqrt(0.5 * d.dim));
            }
            v[k] = code + float(x ? c_.noise / std::sqrt(double(d.dim)) : 1.0) * g(rng);
            norm += double(v[k]) * v[k];
          }
          for (int k = 0; k < d.dim; ++k) v[k] = float(v[k] / std::sqrt(std::max(norm, 1e-30)));
        }
      return d;
    };
    const io::LatLonMap& q = *in.query_truth;
    p.query_desc = describe(q.cols(), q.rows(), [&](int u, int v) -> std::optional<Eigen::Vector3d> {
      const size_t i = size_t(v) * q.cols() + u;
      if (!q.valid.data[i] || q.alt.empty()) return std::nullopt;
      return ref.earth.to_ecef({q.lat.data[i], q.lon.data[i], q.alt.data[i]});
    });
    p.ref_desc = describe(ref.width(), ref.height(), [&](int u, int v) -> std::optional<Eigen::Vector3d> {
      const size_t i = size_t(v) * ref.width() + u;
      if (!ref.valid.data[i]) return std::nullopt;
      return ref.ecef.data[i];
    });
    return p;
  }

 private:
  DescriptorCode c_;
  std::vector<Eigen::Vector3d> freq_;
  std::vector<double> phase_;
};

struct Noise {
  double scale = 1, rot_deg = 0, depth = 0, outliers = 0;
  uint64_t seed = 0;
};

class NoisyBackbone : public Backbone {
 public:
  explicit NoisyBackbone(Noise n) : n_(n) {}
  std::string name() const override {
    std::ostringstream s;
    s << "noisy:scale=" << n_.scale << ",rot_deg=" << n_.rot_deg << ",depth=" << n_.depth << ",outliers=" << n_.outliers
      << ",seed=" << n_.seed;
    return s.str();
  }
  PointMaps predict(const BackboneInput& in) const override {
    PointMaps p = OracleBackbone().predict(in);
    std::mt19937_64 rng(n_.seed);
    std::normal_distribution<double> g(0, 1);
    std::uniform_real_distribution<double> u(0, 1);
    const Eigen::Vector3d axis = Eigen::Vector3d(g(rng), g(rng), g(rng)).normalized();
    const Eigen::Matrix3f R = Eigen::AngleAxisd(n_.rot_deg * M_PI / 180, axis).toRotationMatrix().cast<float>();
    Eigen::AlignedBox3f box;
    for (const auto& x : p.ref_points)
      if (finite3(x)) box.extend(x);
    auto perturb = [&](std::vector<Eigen::Vector3f>& pts, bool rotate) {
      for (auto& x : pts) {
        if (!finite3(x)) continue;
        if (rotate) x = R * x;
        if (n_.depth > 0) x *= float(1 + n_.depth * g(rng));
        if (rotate && n_.outliers > 0 && u(rng) < n_.outliers)
          x = box.min() + (box.max() - box.min()).cwiseProduct(Eigen::Vector3f(float(u(rng)), float(u(rng)), float(u(rng))));
        x *= float(n_.scale);
      }
    };
    perturb(p.ref_points, false);
    perturb(p.query_points, true);
    return p;
  }

 private:
  Noise n_;
};
}  // namespace

namespace {
std::map<std::string, BackboneFactory>& backbone_registry() {
  static std::map<std::string, BackboneFactory> r;
  return r;
}

// "key=number,key=number" of a backbone spec, in order.
std::vector<std::pair<std::string, double>> numeric_options(const std::string& options) {
  std::vector<std::pair<std::string, double>> out;
  std::stringstream ss(options);
  for (std::string kv; std::getline(ss, kv, ',');) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos) fail("backbone option '" + kv + "' must look like key=value");
    try {
      out.emplace_back(kv.substr(0, eq), std::stod(kv.substr(eq + 1)));
    } catch (const std::exception&) {
      fail("backbone option '" + kv + "' needs a number");
    }
  }
  return out;
}
}  // namespace

void register_backbone(const std::string& name, BackboneFactory factory) { backbone_registry()[name] = std::move(factory); }

std::unique_ptr<Backbone> make_backbone(const std::string& spec) {
  if (spec == "oracle") return std::make_unique<OracleBackbone>();
  const std::string name = spec.substr(0, spec.find(':'));
  if (const auto it = backbone_registry().find(name); it != backbone_registry().end())
    return it->second(spec.size() > name.size() ? spec.substr(name.size() + 1) : "");
  if (spec == "oracle-desc" || spec.rfind("oracle-desc:", 0) == 0) {
    DescriptorCode c;
    for (const auto& [k, v] : numeric_options(spec.size() > 12 ? spec.substr(12) : "")) {
      if (k == "noise") c.noise = v;
      else if (k == "dim") c.dim = int(v);
      else if (k == "side") c.side = v;
      else if (k == "seed") c.seed = uint64_t(v);
      else fail("unknown oracle-desc option '" + k + "' (noise, dim, side, seed)");
    }
    if (c.noise < 0 || c.dim < 2 || c.dim > 1024 || c.dim % 2 || c.side < 16 || c.side > 4096)
      fail("oracle-desc backbone: options out of range (noise >= 0, even dim 2-1024, side 16-4096)");
    return std::make_unique<OracleDescriptorBackbone>(c);
  }
  if (spec == "noisy" || spec.rfind("noisy:", 0) == 0) {
    Noise n;
    for (const auto& [k, v] : numeric_options(spec.size() > 6 ? spec.substr(6) : "")) {
      if (k == "scale") n.scale = v;
      else if (k == "rot_deg") n.rot_deg = v;
      else if (k == "depth") n.depth = v;
      else if (k == "outliers") n.outliers = v;
      else if (k == "seed") n.seed = uint64_t(v);
      else fail("unknown noisy-backbone option '" + k + "' (scale, rot_deg, depth, outliers, seed)");
    }
    if (!(n.scale > 0) || n.depth < 0 || n.outliers < 0 || n.outliers > 1) fail("noisy backbone: options out of range");
    return std::make_unique<NoisyBackbone>(n);
  }
  std::string known = "oracle, oracle-desc[:noise=..,dim=..,side=..,seed=..], noisy[:scale=..,rot_deg=..,depth=..,outliers=..,seed=..]";
  for (const auto& [n, f] : backbone_registry()) known += ", " + n;
  fail("unknown backbone '" + spec + "' (" + known + ")");
}

}  // namespace skyreg::recon
