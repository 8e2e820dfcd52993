#pragma once
// Coordinate reference system transforms through PROJ: any CRS PROJ understands (EPSG code,
// WKT, PROJ string, PROJJSON) to geodetic latitude/longitude on its datum (WGS84 / EPSG:4326 by default).
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "skyreg/geo/earth_model.hpp"

namespace skyreg::geo {

// What a raster's or a point cloud's CRS is, as far as placing it on the Earth needs: its horizontal
// part (with a BoundCRS's transformation to WGS84 kept, a compound CRS's vertical part dropped), the
// unit of its axes, and the unit of its heights when it declares one.
struct CrsDescription {
  std::string name;              // of the horizontal CRS (a BoundCRS's base)
  bool geographic = false;       // horizontal axes are angles (latitude, longitude)
  double linear_unit_m = 0;      // projected: metres per axis unit (0.3048006096 for US survey feet); 0 geographic
  std::string linear_unit;       // "metre", "US survey foot", "degree", ...
  double vertical_unit_m = 0;    // metres per unit of a vertical CRS or a 3D CRS's height axis; 0 when none
  std::string vertical_unit;     // its name ("metre", "US survey foot"); empty when none
  std::string vertical_name;     // the vertical CRS's name (e.g. "NAVD88 height (ftUS)"); empty when none
  bool bound = false;            // carries an explicit transformation to a hub CRS (TOWGS84 in WKT1)
  bool wgs84_geographic = false; // the horizontal part is EPSG:4326 itself (any axis order): lon/lat need no PROJ
  std::string horizontal_wkt;    // the horizontal part as WKT2:2019 (what the lat/lon transforms take)
};
// Throws skyreg::Error, naming the CRS, when PROJ cannot read it or it cannot be placed on the Earth
// (engineering/local, geocentric or purely vertical CRSs).
CrsDescription describe_crs(const std::string& crs);

// Whether two CRS definitions (WKT, EPSG:n, PROJ strings) describe the same CRS, whatever their
// spelling (PROJ's equivalence test); false when either cannot be read.
bool same_crs(const std::string& a, const std::string& b);

// Metres per unit of a length-unit name as GDAL writes band units ("m", "metre", "ft", "foot",
// "US survey foot", "ftUS", ...); 0 for a name it does not know or an empty one.
double length_unit_m(const std::string& unit_name);

class CrsTransform {
 public:
  // Coordinates are taken in "visualisation order" (easting/longitude first, northing/latitude second,
  // height third), whatever axis order the CRS definition declares. Throws skyreg::Error when
  // PROJ cannot understand a CRS or build the transform.
  CrsTransform(const std::string& source_crs, const std::string& target_crs = "EPSG:4326");
  ~CrsTransform();
  CrsTransform(const CrsTransform&) = delete;
  CrsTransform& operator=(const CrsTransform&) = delete;
  CrsTransform(CrsTransform&&) noexcept;

  // Source (x, y, z) -> target (x, y, z), in visualisation order. Throws on a failed point.
  Eigen::Vector3d forward(const Eigen::Vector3d& p) const;
  Eigen::Vector3d inverse(const Eigen::Vector3d& p) const;
  // In place over n points stored as separate arrays (z may be null). Failed points become NaN.
  void forward(size_t n, double* x, double* y, double* z) const;
  void inverse(size_t n, double* x, double* y, double* z) const;

  // For a geographic target: (lat, lon, height) of a source point.
  Geodetic to_geodetic(double x, double y, double z = 0.0) const;

  std::string source_name() const;
  // Linear unit of the source CRS's horizontal axes in metres (1 for metres, 0.3048006096 for US survey
  // feet; 0 when they are angular). A BoundCRS or compound CRS answers for its horizontal part.
  double source_linear_unit_m() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A CrsTransform for many threads at once (PROJ objects are not thread-safe): each call borrows one
// of a pool, made on demand, so concurrent calls never wait on each other's PROJ work.
class SharedCrsTransform {
 public:
  SharedCrsTransform(std::string source_crs, std::string target_crs = "EPSG:4326");
  ~SharedCrsTransform();
  Eigen::Vector3d forward(const Eigen::Vector3d& p) const;
  Eigen::Vector3d inverse(const Eigen::Vector3d& p) const;
  // In place over n points (z may be null); failed points become NaN.
  void forward(size_t n, double* x, double* y, double* z) const;
  void inverse(size_t n, double* x, double* y, double* z) const;

 private:
  std::unique_ptr<CrsTransform> borrow() const;
  void give_back(std::unique_ptr<CrsTransform> t) const;
  template <class F>
  auto with(F f) const;  // f(one of the pool's transforms)
  std::string source_, target_;
  mutable std::mutex mutex_;
  mutable std::vector<std::unique_ptr<CrsTransform>> idle_;
};

}  // namespace skyreg::geo
