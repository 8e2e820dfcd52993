#include "skyreg/geo/crs.hpp"

#include <proj.h>

#include <cmath>
#include <limits>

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

void CrsTransform::forward(size_t n, double* x, double* y, double* z) const {
  static double zero = 0;
  proj_trans_generic(impl_->pj, PJ_FWD, x, sizeof(double), n, y, sizeof(double), n, z ? z : &zero,
                     z ? sizeof(double) : 0, z ? n : 1, nullptr, 0, 0);
  for (size_t i = 0; i < n; ++i)
    if (x[i] == HUGE_VAL || y[i] == HUGE_VAL) {
      x[i] = y[i] = std::numeric_limits<double>::quiet_NaN();
      if (z) z[i] = x[i];
    }
}

Geodetic CrsTransform::to_geodetic(double x, double y, double z) const {
  const auto r = forward(Eigen::Vector3d(x, y, z));
  return {r.y(), r.x(), r.z()};
}

std::string CrsTransform::source_name() const {
  const char* n = proj_get_name(impl_->source);
  return n ? n : "";
}

double CrsTransform::source_linear_unit_m() const {
  PJ* crs = impl_->source;
  PJ* horizontal = nullptr;
  if (proj_get_type(crs) == PJ_TYPE_COMPOUND_CRS) horizontal = proj_crs_get_sub_crs(impl_->ctx, crs, 0);
  PJ* cs = proj_crs_get_coordinate_system(impl_->ctx, horizontal ? horizontal : crs);
  double factor = 0;
  const char* unit_type = nullptr;
  if (cs && proj_cs_get_axis_info(impl_->ctx, cs, 0, nullptr, nullptr, nullptr, &factor, nullptr, nullptr,
                                  nullptr) &&
      proj_cs_get_type(impl_->ctx, cs) == PJ_CS_TYPE_ELLIPSOIDAL)
    factor = 0;
  (void)unit_type;
  if (cs) proj_destroy(cs);
  if (horizontal) proj_destroy(horizontal);
  return factor;
}

}  // namespace skyreg::geo
