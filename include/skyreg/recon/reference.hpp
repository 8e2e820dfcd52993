#pragma once
// A geodetically accurate reference image: colour plus the ECEF point of every pixel, either an
// orthorectified tile (GeoTIFF on a lat/lon grid + surface model) or a perspective view (frame NPZ:
// depth + ECEF camera). Query pixels take their lat/lon from it (Sec. 3.3 and 5.1 of the paper).
#include <memory>
#include <array>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/core/raster.hpp"
#include "skyreg/geo/crs.hpp"
#include "skyreg/geo/earth_model.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/skyreg_formats.hpp"

namespace skyreg::recon {

// Where a reference's heights came from, for summary.json and the messages.
struct SurfaceSource {
  std::string kind = "none";  // "dsm", "flat" (a given ground altitude), "depth" (perspective), "none"
  std::string path;           // the DSM's file
  bool warped = false;        // resampled onto the tile's grid (another grid or CRS)
  double unit_m = 1;          // metres per DSM value
  std::string unit;           // its name ("metre", "US survey foot")
  std::string unit_from;      // how it was known: "band unit", "vertical CRS", "--dem-unit", "assumed ..."
  double flat_alt_m = 0;      // kind "flat"
  size_t uncovered_pixels = 0;  // tile pixels with imagery that the DSM leaves without a height (invalid)
  // The 3D methods (pnp-dem, point maps) need heights; homography and center do not.
  bool has_heights() const { return kind != "none"; }
};

// Which part of a tile file a reference holds and how it was read.
struct TileRead {
  std::string crs_name;
  int file_width = 0, file_height = 0;  // the whole file
  int x0 = 0, y0 = 0, w = 0, h = 0;     // the window read, in the file's pixels (the whole file: 0, 0, W, H)
  double scale = 1;                     // file pixels per reference pixel (1: native resolution)
  int overviews = 0;                    // the file's overview levels
  // "rows" or "columns" when the file's grid is a mirror image of the ground (south-up, or east to
  // west) and was read mirrored back, so that it looks like the photo; "" otherwise.
  std::string mirrored;
  // The file's bands of colour (alpha and mask left out), the 0-based ones taken as red, green and
  // blue, and how that was known (io::GeoRaster::rgb_from).
  int colour_bands = 0;
  std::array<int, 3> rgb_bands{0, 1, 2};
  std::string rgb_from;
  bool windowed() const { return w != file_width || h != file_height; }
};

struct GeoReference {
  cv::Mat bgr;
  Raster<Eigen::Vector3d> ecef;  // per pixel; NaN where unknown
  Raster<uint8_t> valid;
  io::LatLonMap geodetic;        // the same points as lat/lon/alt on `earth` (filled by the loaders)
  geo::EarthModel earth = geo::EarthModel::sphere();
  std::optional<camera::PinholeCamera> camera;  // perspective references
  std::optional<io::GeoRaster> grid;            // orthographic tiles: their grid (geotransform and CRS, any CRS)
  // Orthographic tiles not on EPSG:4326 itself: grid CRS <-> WGS84 lon/lat (PROJ); null otherwise.
  std::shared_ptr<const geo::SharedCrsTransform> grid_to_lonlat;
  SurfaceSource surface;
  std::optional<TileRead> tile_read;            // orthographic tiles
  // Perspective references: pixels with a depth that the image's alpha marks transparent (left invalid).
  size_t transparent_pixels = 0;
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
  // Pixel of a lat/lon on an orthographic tile's grid, through PROJ for a grid in another CRS
  // (nullopt for perspective references, or where PROJ cannot take the point). Thread-safe.
  std::optional<Eigen::Vector2d> tile_pixel(double lat_deg, double lon_deg) const;
  // The same for n points at once (NaN where PROJ cannot take one); throws for perspective references.
  void tile_pixels(size_t n, const double* lat_deg, const double* lon_deg, double* u, double* v) const;
};

// An RGB GeoTIFF and a surface-model GeoTIFF, each in any CRS and on any grid (the whole file;
// tile_reference.hpp has the options: no DSM, windows, units).
GeoReference load_tile_reference(const std::string& tile_tif, const std::string& dem_tif,
                                 const geo::EarthModel& earth);
// A perspective reference: its image and its frame NPZ (depth + camera).
GeoReference load_frame_reference(const std::string& image, const std::string& frame_npz,
                                  const geo::EarthModel& earth);

}  // namespace skyreg::recon
