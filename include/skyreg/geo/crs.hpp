#pragma once
// Coordinate reference system transforms through PROJ: any CRS PROJ understands (EPSG code,
// WKT, PROJ string, PROJJSON) to geodetic latitude/longitude on its datum (WGS84 / EPSG:4326 by default).
#include <memory>
#include <string>

#include "skyreg/geo/earth_model.hpp"

namespace skyreg::geo {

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

  // For a geographic target: (lat, lon, height) of a source point.
  Geodetic to_geodetic(double x, double y, double z = 0.0) const;

  std::string source_name() const;
  // Linear unit of the source CRS's first axis in metres (1 for metres, 0.3048006096 for US survey feet;
  // 0 when the axis is angular).
  double source_linear_unit_m() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace skyreg::geo
