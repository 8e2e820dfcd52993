#pragma once
// A geodetically accurate reference image: colour plus the ECEF point of every pixel, either an
// orthorectified tile (GeoTIFF on a lat/lon grid + surface model) or a perspective view (frame NPZ:
// depth + ECEF camera). Query pixels take their lat/lon from it (Sec. 3.3 and 5.1 of the paper).
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/core/raster.hpp"
#include "skyreg/geo/earth_model.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/skyreg_formats.hpp"

namespace skyreg::recon {

struct GeoReference {
  cv::Mat bgr;
  Raster<Eigen::Vector3d> ecef;  // per pixel; NaN where unknown
  Raster<uint8_t> valid;
  io::LatLonMap geodetic;        // the same points as lat/lon/alt on `earth` (filled by the loaders)
  geo::EarthModel earth = geo::EarthModel::sphere();
  std::optional<camera::PinholeCamera> camera;  // perspective references
  std::optional<io::GeoRaster> grid;            // orthographic tiles: the lat/lon grid (geotransform, CRS)
  int width() const { return ecef.cols; }
  int height() const { return ecef.rows; }

  // ECEF at a fractional pixel (centre convention), bilinear over the four neighbours; nullopt
  // off the image or where a neighbour is unknown.
  std::optional<Eigen::Vector3d> ecef_at(double u, double v) const;
  // lat/lon/alt at a fractional pixel. Bilinear in lat/lon/alt rather than in ECEF plus a conversion:
  // over one pixel the two differ by ~(pixel size)^2 / R (1e-7 m for a metre), and this is 5x faster,
  // which matters for the per-pixel transfer. Longitudes are unwrapped across +-180 within the cell.
  bool geodetic_at(double u, double v, double& lat, double& lon, double& alt) const;
  // Fills `geodetic` from `ecef` (the loaders call it; call it after changing ecef by hand).
  void update_geodetic();
  // Pixel of a lat/lon on an orthographic tile's grid (nullopt for perspective references).
  std::optional<Eigen::Vector2d> tile_pixel(double lat_deg, double lon_deg) const;
};

// An RGB GeoTIFF on a geographic (lat/lon) grid and a surface-model GeoTIFF on the same grid.
GeoReference load_tile_reference(const std::string& tile_tif, const std::string& dem_tif,
                                 const geo::EarthModel& earth);
// A perspective reference: its image and its frame NPZ (depth + camera).
GeoReference load_frame_reference(const std::string& image, const std::string& frame_npz,
                                  const geo::EarthModel& earth);

}  // namespace skyreg::recon
