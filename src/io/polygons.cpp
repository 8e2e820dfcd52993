#include "skyreg/io/polygons.hpp"

#include <algorithm>
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

#include "gdal_api.hpp"
#include "skyreg/core/error.hpp"

namespace skyreg::io {

namespace {
double twice_signed_area(const Ring& r) {
  double a = 0;
  for (size_t k = 0; k < r.size(); ++k) {
    const auto& p = r[k];
    const auto& q = r[(k + 1) % r.size()];
    a += p[0] * q[1] - q[0] * p[1];
  }
  return a;
}

Ring oriented(Ring r, bool counter_clockwise) {
  if ((twice_signed_area(r) > 0) != counter_clockwise) std::reverse(r.begin(), r.end());
  return r;
}

Ring ring_of(const nlohmann::json& coords) {  // GeoJSON ring (closed) -> open ring
  Ring r;
  for (const auto& p : coords) r.push_back({p[0].get<double>(), p[1].get<double>()});
  if (r.size() > 1 && r.front() == r.back()) r.pop_back();
  return r;
}

void collect(const nlohmann::json& g, std::vector<Polygon>& out) {
  const std::string type = g.value("type", "");
  const auto add = [&](const nlohmann::json& rings) {
    if (rings.empty()) return;
    Polygon p;
    p.exterior = oriented(ring_of(rings[0]), true);
    for (size_t k = 1; k < rings.size(); ++k) p.holes.push_back(oriented(ring_of(rings[k]), false));
    if (p.exterior.size() >= 3) out.push_back(std::move(p));
  };
  if (type == "Polygon") add(g["coordinates"]);
  if (type == "MultiPolygon")
    for (const auto& rings : g["coordinates"]) add(rings);
  if (type == "GeometryCollection")  // make-valid's leftovers (lines, points) are not areas
    for (const auto& part : g["geometries"]) collect(part, out);
}
}  // namespace

std::vector<Polygon> valid_polygons(const std::vector<Ring>& exteriors) {
  std::vector<Polygon> given;
  std::string wkt = "MULTIPOLYGON (";
  char b[64];
  for (size_t i = 0; i < exteriors.size(); ++i) {
    if (exteriors[i].size() < 3) continue;
    wkt += std::string(given.empty() ? "" : ",") + "((";
    for (size_t k = 0; k <= exteriors[i].size(); ++k) {
      const auto& p = exteriors[i][k % exteriors[i].size()];
      std::snprintf(b, sizeof b, "%s%.12g %.12g", k ? "," : "", p[0], p[1]);
      wkt += b;
    }
    wkt += "))";
    given.push_back({oriented(exteriors[i], true), {}});
  }
  wkt += ")";
  if (given.empty()) return given;
  const detail::GdalApi& g = detail::gdal();
  OGRGeometryH geom = nullptr;
  char* text = wkt.data();
  if (g.OGR_G_CreateFromWkt(&text, nullptr, &geom) != OGRERR_NONE || !geom)
    fail("footprint: OGR cannot read its polygon: " + detail::gdal_error(g));
  struct Free {
    const detail::GdalApi& g;
    OGRGeometryH h;
    ~Free() { if (h) g.OGR_G_DestroyGeometry(h); }
  } keep{g, geom};
  if (g.OGR_G_IsValid(geom)) return given;
  char** options = g.CSLSetNameValue(nullptr, "METHOD", "STRUCTURE");
  OGRGeometryH fixed = g.OGR_G_MakeValidEx(geom, options);
  g.CSLDestroy(options);
  if (!fixed) return given;  // GEOS without make-valid: the rings as they are
  Free keep_fixed{g, fixed};
  char** json_options = g.CSLSetNameValue(nullptr, "COORDINATE_PRECISION", "9");
  char* json = g.OGR_G_ExportToJsonEx(fixed, json_options);
  g.CSLDestroy(json_options);
  if (!json) return given;
  const nlohmann::json parsed = nlohmann::json::parse(json, nullptr, false);
  g.VSIFree(json);
  std::vector<Polygon> out;
  if (!parsed.is_discarded()) collect(parsed, out);
  return out.empty() ? given : out;
}

}  // namespace skyreg::io
