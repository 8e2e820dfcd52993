#include "skyreg/geo/crs.hpp"

#include <proj.h>
#include <proj_experimental.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>
#include <utility>

#include "skyreg/core/error.hpp"

namespace skyreg::geo {

struct CrsTransform::Impl {
  PJ_CONTEXT* ctx = nullptr;
  PJ* pj = nullptr;
  PJ* source = nullptr;
  ~Impl() {
    if (source) proj_destroy(source);
    if (pj) proj_destroy(pj);
    if (ctx) proj_context_destroy(ctx);
  }
};

namespace {
std::string proj_error(PJ_CONTEXT* ctx) {
  const int code = proj_context_errno(ctx);
  const char* msg = code ? proj_context_errno_string(ctx, code) : nullptr;
  return msg ? msg : "unknown PROJ error";
}

struct Owned {  // a PJ object, destroyed with its scope
  PJ* p = nullptr;
  Owned() = default;
  explicit Owned(PJ* x) : p(x) {}
  Owned(const Owned&) = delete;
  Owned& operator=(Owned&& o) noexcept {
    std::swap(p, o.p);
    return *this;
  }
  ~Owned() {
    if (p) proj_destroy(p);
  }
};

struct Context {  // a PROJ context of its own (PJ objects are not shared between threads), quiet
  PJ_CONTEXT* c = proj_context_create();
  Context() { proj_log_level(c, PJ_LOG_NONE); }
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;
  ~Context() { proj_context_destroy(c); }
};

// The compound CRS within `crs` as a new object: itself, or a BoundCRS's base; null if none.
PJ* compound_part(PJ_CONTEXT* ctx, PJ* crs) {
  if (proj_get_type(crs) == PJ_TYPE_COMPOUND_CRS) return proj_clone(ctx, crs);
  if (proj_get_type(crs) != PJ_TYPE_BOUND_CRS) return nullptr;
  Owned base{proj_get_source_crs(ctx, crs)};
  if (!base.p || proj_get_type(base.p) != PJ_TYPE_COMPOUND_CRS) return nullptr;
  return std::exchange(base.p, nullptr);
}

// The horizontal part of a CRS as a new object: a compound CRS's first component, a BoundCRS over a
// compound one rebuilt as the bound horizontal part (the datum shift applies to the horizontal
// datum), anything else as it is. `bound` tells whether the result is a BoundCRS.
PJ* horizontal_part(PJ_CONTEXT* ctx, PJ* crs, bool& bound) {
  Owned compound{compound_part(ctx, crs)};
  if (!compound.p) {
    bound = proj_get_type(crs) == PJ_TYPE_BOUND_CRS;
    return proj_clone(ctx, crs);
  }
  PJ* h = proj_crs_get_sub_crs(ctx, compound.p, 0);
  bound = h && proj_get_type(h) == PJ_TYPE_BOUND_CRS;
  if (!h || bound || proj_get_type(crs) != PJ_TYPE_BOUND_CRS) return h;
  // The BoundCRS's transformation, on its horizontal part.
  bound = true;
  Owned plain{h}, hub{proj_get_target_crs(ctx, crs)}, op{proj_crs_get_coordoperation(ctx, crs)};
  if (!hub.p || !op.p) return nullptr;
  return proj_crs_create_bound_crs(ctx, plain.p, hub.p, op.p);
}

struct AxisUnit {
  double factor = 0;  // to metres or radians
  bool angular = false;
  std::string name;
};
AxisUnit axis_unit(PJ_CONTEXT* ctx, PJ* crs, int axis) {
  AxisUnit u;
  Owned cs{proj_crs_get_coordinate_system(ctx, crs)};
  if (!cs.p || axis >= proj_cs_get_axis_count(ctx, cs.p)) return u;
  const char* unit_name = nullptr;
  if (!proj_cs_get_axis_info(ctx, cs.p, axis, nullptr, nullptr, nullptr, &u.factor, &unit_name, nullptr, nullptr))
    return AxisUnit{};
  u.name = unit_name ? unit_name : "";
  const PJ_COORDINATE_SYSTEM_TYPE type = proj_cs_get_type(ctx, cs.p);
  u.angular = type == PJ_CS_TYPE_ELLIPSOIDAL && axis < 2;
  return u;
}
int axis_count(PJ_CONTEXT* ctx, PJ* crs) {
  Owned cs{proj_crs_get_coordinate_system(ctx, crs)};
  return cs.p ? proj_cs_get_axis_count(ctx, cs.p) : 0;
}
}  // namespace

CrsTransform::CrsTransform(const std::string& source_crs, const std::string& target_crs)
    : impl_(std::make_unique<Impl>()) {
  impl_->ctx = proj_context_create();  // own context: PJ objects are not shared between threads
  proj_log_level(impl_->ctx, PJ_LOG_NONE);
  impl_->source = proj_create(impl_->ctx, source_crs.c_str());
  if (!impl_->source) fail("CRS '" + source_crs.substr(0, 80) + "' not understood by PROJ: " + proj_error(impl_->ctx));
  PJ* raw = proj_create_crs_to_crs(impl_->ctx, source_crs.c_str(), target_crs.c_str(), nullptr);
  if (!raw)
    fail("cannot build a transform from '" + source_crs.substr(0, 80) + "' to '" + target_crs + "': " +
         proj_error(impl_->ctx));
  impl_->pj = proj_normalize_for_visualization(impl_->ctx, raw);
  proj_destroy(raw);
  if (!impl_->pj) fail("cannot normalise the transform to '" + target_crs + "': " + proj_error(impl_->ctx));
}

CrsTransform::~CrsTransform() = default;
CrsTransform::CrsTransform(CrsTransform&&) noexcept = default;

Eigen::Vector3d CrsTransform::forward(const Eigen::Vector3d& p) const {
  PJ_COORD c = proj_coord(p.x(), p.y(), p.z(), 0);
  PJ_COORD r = proj_trans(impl_->pj, PJ_FWD, c);
  if (!std::isfinite(r.xyz.x) || r.xyz.x == HUGE_VAL) fail("PROJ could not transform a point");
  return {r.xyz.x, r.xyz.y, r.xyz.z};
}

Eigen::Vector3d CrsTransform::inverse(const Eigen::Vector3d& p) const {
  PJ_COORD c = proj_coord(p.x(), p.y(), p.z(), 0);
  PJ_COORD r = proj_trans(impl_->pj, PJ_INV, c);
  if (!std::isfinite(r.xyz.x) || r.xyz.x == HUGE_VAL) fail("PROJ could not transform a point");
  return {r.xyz.x, r.xyz.y, r.xyz.z};
}

namespace {
void transform_many(PJ* pj, PJ_DIRECTION dir, size_t n, double* x, double* y, double* z) {
  double zero = 0;
  proj_trans_generic(pj, dir, x, sizeof(double), n, y, sizeof(double), n, z ? z : &zero, z ? sizeof(double) : 0,
                     z ? n : 1, nullptr, 0, 0);
  for (size_t i = 0; i < n; ++i)
    if (x[i] == HUGE_VAL || y[i] == HUGE_VAL || !std::isfinite(x[i]) || !std::isfinite(y[i])) {
      x[i] = y[i] = std::numeric_limits<double>::quiet_NaN();
      if (z) z[i] = x[i];
    }
}
}  // namespace

void CrsTransform::forward(size_t n, double* x, double* y, double* z) const { transform_many(impl_->pj, PJ_FWD, n, x, y, z); }
void CrsTransform::inverse(size_t n, double* x, double* y, double* z) const { transform_many(impl_->pj, PJ_INV, n, x, y, z); }

Geodetic CrsTransform::to_geodetic(double x, double y, double z) const {
  const auto r = forward(Eigen::Vector3d(x, y, z));
  return {r.y(), r.x(), r.z()};
}

std::string CrsTransform::source_name() const {
  const char* n = proj_get_name(impl_->source);
  return n ? n : "";
}

double CrsTransform::source_linear_unit_m() const {
  bool bound = false;
  Owned h{horizontal_part(impl_->ctx, impl_->source, bound)};
  if (!h.p) return 0;
  Owned base{bound ? proj_get_source_crs(impl_->ctx, h.p) : proj_clone(impl_->ctx, h.p)};
  const AxisUnit u = axis_unit(impl_->ctx, base.p, 0);
  return u.angular ? 0.0 : u.factor;
}

SharedCrsTransform::SharedCrsTransform(std::string source_crs, std::string target_crs)
    : source_(std::move(source_crs)), target_(std::move(target_crs)) {
  idle_.push_back(std::make_unique<CrsTransform>(source_, target_));  // a CRS PROJ refuses fails here, not later
}
SharedCrsTransform::~SharedCrsTransform() = default;

std::unique_ptr<CrsTransform> SharedCrsTransform::borrow() const {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!idle_.empty()) {
      std::unique_ptr<CrsTransform> t = std::move(idle_.back());
      idle_.pop_back();
      return t;
    }
  }
  return std::make_unique<CrsTransform>(source_, target_);
}
void SharedCrsTransform::give_back(std::unique_ptr<CrsTransform> t) const {
  std::lock_guard<std::mutex> lock(mutex_);
  idle_.push_back(std::move(t));
}
template <class F>
auto SharedCrsTransform::with(F f) const {
  struct Borrowed {  // given back however f leaves (a failed point throws)
    const SharedCrsTransform* s;
    std::unique_ptr<CrsTransform> t;
    ~Borrowed() { s->give_back(std::move(t)); }
  } b{this, borrow()};
  return f(*b.t);
}
Eigen::Vector3d SharedCrsTransform::forward(const Eigen::Vector3d& p) const {
  return with([&](const CrsTransform& t) { return t.forward(p); });
}
Eigen::Vector3d SharedCrsTransform::inverse(const Eigen::Vector3d& p) const {
  return with([&](const CrsTransform& t) { return t.inverse(p); });
}
void SharedCrsTransform::forward(size_t n, double* x, double* y, double* z) const {
  with([&](const CrsTransform& t) { t.forward(n, x, y, z); });
}
void SharedCrsTransform::inverse(size_t n, double* x, double* y, double* z) const {
  with([&](const CrsTransform& t) { t.inverse(n, x, y, z); });
}

CrsDescription describe_crs(const std::string& crs) {
  const Context context;
  PJ_CONTEXT* ctx = context.c;
  const std::string shown = crs.size() > 80 ? crs.substr(0, 77) + "..." : crs;
  Owned src{proj_create(ctx, crs.c_str())};
  if (!src.p) fail("CRS '" + shown + "' not understood by PROJ: " + proj_error(ctx));
  if (!proj_is_crs(src.p)) fail("'" + shown + "' is not a coordinate reference system");
  CrsDescription d;
  Owned h{horizontal_part(ctx, src.p, d.bound)};
  if (!h.p) fail("CRS '" + shown + "': PROJ cannot separate its horizontal part: " + proj_error(ctx));
  Owned base{d.bound ? proj_get_source_crs(ctx, h.p) : proj_clone(ctx, h.p)};
  const char* name = proj_get_name(base.p);
  d.name = name ? name : "";
  const PJ_TYPE type = proj_get_type(base.p);
  const auto refuse = [&](const std::string& what) {
    fail("CRS '" + (d.name.empty() ? shown : d.name) + "' is " + what +
         ": skyreg needs a geographic or projected CRS to place a raster on the Earth");
  };
  switch (type) {
    case PJ_TYPE_GEOGRAPHIC_2D_CRS:
    case PJ_TYPE_GEOGRAPHIC_3D_CRS: d.geographic = true; break;
    case PJ_TYPE_PROJECTED_CRS: d.geographic = false; break;
    case PJ_TYPE_GEOCENTRIC_CRS: refuse("geocentric"); break;
    case PJ_TYPE_ENGINEERING_CRS: refuse("an engineering (local) CRS"); break;
    case PJ_TYPE_VERTICAL_CRS: refuse("vertical only"); break;
    default: refuse("of a kind PROJ cannot place on the Earth");
  }
  const AxisUnit hu = axis_unit(ctx, base.p, 0);
  if (hu.factor <= 0) fail("CRS '" + d.name + "': its axes have no usable unit");
  if (d.geographic != hu.angular) refuse(d.geographic ? "geographic with linear axes" : "projected with angular axes");
  d.linear_unit = hu.name;
  d.linear_unit_m = d.geographic ? 0.0 : hu.factor;
  // Heights: a compound CRS's vertical part, or a 3D CRS's third axis.
  if (Owned compound{compound_part(ctx, src.p)}; compound.p) {
    Owned v{proj_crs_get_sub_crs(ctx, compound.p, 1)};
    if (v.p && proj_get_type(v.p) == PJ_TYPE_BOUND_CRS) v = Owned{proj_get_source_crs(ctx, v.p)};
    if (v.p) {
      const char* vn = proj_get_name(v.p);
      d.vertical_name = vn ? vn : "";
      const AxisUnit vu = axis_unit(ctx, v.p, 0);
      if (vu.factor > 0 && !vu.angular) {
        d.vertical_unit_m = vu.factor;
        d.vertical_unit = vu.name;
      }
    }
  } else if (axis_count(ctx, base.p) == 3) {
    const AxisUnit vu = axis_unit(ctx, base.p, 2);
    if (vu.factor > 0 && !vu.angular) {
      d.vertical_unit_m = vu.factor;
      d.vertical_unit = vu.name;
      d.vertical_name = "ellipsoidal height";
    }
  }
  if (d.geographic && !d.bound) {
    Owned wgs84{proj_create(ctx, "EPSG:4326")};
    d.wgs84_geographic =
        wgs84.p && proj_is_equivalent_to_with_ctx(ctx, base.p, wgs84.p, PJ_COMP_EQUIVALENT_EXCEPT_AXIS_ORDER_GEOGCRS);
  }
  const char* wkt = proj_as_wkt(ctx, h.p, PJ_WKT2_2019, nullptr);
  if (!wkt) fail("CRS '" + d.name + "': PROJ cannot write its horizontal part: " + proj_error(ctx));
  d.horizontal_wkt = wkt;
  return d;
}

bool same_crs(const std::string& a, const std::string& b) {
  if (a == b) return true;
  const Context context;
  const Owned x{proj_create(context.c, a.c_str())}, y{proj_create(context.c, b.c_str())};
  return x.p && y.p && proj_is_equivalent_to_with_ctx(context.c, x.p, y.p, PJ_COMP_EQUIVALENT);
}

double length_unit_m(const std::string& unit_name) {
  std::string u;
  for (const char c : unit_name)
    if (!std::isspace(static_cast<unsigned char>(c)) && c != '_' && c != '-' && c != '.') u += char(std::tolower(c));
  if (u == "m" || u == "metre" || u == "meter" || u == "metres" || u == "meters") return 1.0;
  if (u == "ft" || u == "foot" || u == "feet" || u == "internationalfoot" || u == "intlfoot" || u == "footintl" ||
      u == "intfoot")
    return 0.3048;
  // ESRI writes Foot_US; PROJ/EPSG "US survey foot", GDAL also "foot (US survey)"
  if (u == "usft" || u == "ftus" || u == "ussurveyfoot" || u == "ussurveyfeet" || u == "usfoot" || u == "usfeet" ||
      u == "surveyfoot" || u == "footus" || u == "foot(ussurvey)" || u == "ussurveyft")
    return 1200.0 / 3937.0;
  if (u == "cm" || u == "centimetre" || u == "centimeter") return 0.01;
  if (u == "mm" || u == "millimetre" || u == "millimeter") return 0.001;
  return 0.0;
}

}  // namespace skyreg::geo
