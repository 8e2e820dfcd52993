#pragma once
// Georeferenced rasters (GeoTIFF and anything else GDAL reads): bands, geotransform and CRS.
#include <array>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

namespace skyreg::io {

struct GeoRaster {
  int width = 0, height = 0;
  std::vector<cv::Mat> bands;  // one single-channel Mat per band (CV_8U, CV_16U, CV_32F, CV_64F, ...)
  std::vector<std::string> band_names;
  // GDAL affine geotransform: x = g0 + col*g1 + row*g2, y = g3 + col*g4 + row*g5, for the pixel corner.
  std::array<double, 6> geotransform{0, 1, 0, 0, 0, 1};
  bool has_geotransform = false;
  std::string crs_wkt;  // WKT as read (empty when the file has no CRS); writing also takes "EPSG:n" or PROJ strings
  std::optional<double> nodata;
  // Band 1's unit (GDAL's unit type, e.g. "m", "US survey foot"; often empty; written to every band
  // when set), and as read only: its overview count and block size, and the GDAL driver ("GTiff", ...).
  std::string unit;
  int overviews = 0;
  int block_width = 0, block_height = 0;
  int alpha_band = 0;  // 1-based band whose colour interpretation is alpha; 0: none
  // As read: the 0-based bands that hold red, green and blue, and how that was known: "colour
  // interpretation" (GDAL's, all three), "band names" (descriptions red/green/blue, as multispectral
  // mosaics name theirs, blue first), "first three" (neither says), "grey" (fewer than three colour
  // bands: band 1 for all three), "colour table".
  std::array<int, 3> rgb_bands{0, 1, 2};
  std::string rgb_from = "first three";
  // As read: the file has a per-dataset mask of its own (a GeoTIFF's internal mask, as JPEG-compressed
  // orthophotos carry, or a .msk file), read as a last band named "mask" (0 = no data) and taken as
  // the alpha band (a colour table's is taken into the alpha band its colours are read with). GDAL's
  // masks from nodata or an alpha band are not this (they are read as such).
  bool mask_band = false;
  // Band 1's scale and offset (value = stored * scale + offset), as read; read_bands gives stored values.
  double scale = 1, offset = 0;
  // As read: the file is one band of colour-table indices, and its pixels were read as the table's
  // red, green, blue and alpha bands (the nodata index transparent; `nodata` then unset).
  bool palette = false;
  int gcp_count = 0;  // as read: ground control points (a raster placed by GCPs or RPCs has no geotransform)
  bool has_rpc = false;
  std::string driver;
  std::vector<std::pair<std::string, std::string>> metadata;  // dataset metadata items; written, not read

  // CRS coordinates (x, y) of the centre of pixel (col u, row v), per the project's pixel convention.
  cv::Point2d pixel_center_to_crs(double u, double v) const;
  // Inverse of the above (fractional pixel coordinates, centre convention).
  cv::Point2d crs_to_pixel_center(double x, double y) const;
};

// 255 where a band holds no value (CV_8U): the nodata value as the band stores it, NaN or infinity.
cv::Mat no_data(const cv::Mat& band, const std::optional<double>& nodata);
// 255 where a pixel has imagery, 0 where not: no value in every band but the alpha band (no_data),
// or transparent (0) in the alpha band or mask. Needs the pixels.
cv::Mat imagery_mask(const GeoRaster& r);
// Where an alpha band (or the file's own mask, read as one) is above 0 (CV_8U, 255); empty without one.
cv::Mat opaque_mask(const GeoRaster& r);

// A TIFF by its first bytes (classic or BigTIFF); false for a file that cannot be read.
bool is_tiff_file(const std::string& path);

// A dataset metadata item of the file ("" when it has none), e.g. the SKYREG_EARTH skyreg writes.
std::string read_metadata_item(const std::string& path, const std::string& key);

// Reads all bands as stored. Throws a clear error for a missing or unreadable file. Without
// `read_pixels`, only the size, georeferencing and band names (`bands` stays empty).
GeoRaster read_georaster(const std::string& path, bool read_pixels = true);
// Requires a geotransform and a CRS; throws "<path>: has no georeferencing (no CRS): <hint>" otherwise
// (without ": <hint>" when the hint is empty).
GeoRaster read_georeferenced(const std::string& path, bool read_pixels = true, const std::string& hint = "");

// Pixels [x0, x0 + w) x [y0, y0 + h) of every band, read into out_w x out_h pixels: GDAL reads only
// the blocks the window touches, and a smaller output is averaged, from the file's overviews where
// it has them (a COG or a tiled GeoTIFF with overviews, a VRT of such files). The geotransform is
// the window's at the output size. Throws for a window off the raster.
GeoRaster read_georaster_window(const std::string& path, int x0, int y0, int w, int h, int out_w, int out_h);

// Band 1 of `path` resampled onto `grid` (its width, height, geotransform and CRS) with GDAL's warper:
// from the file's own CRS, bilinear, nodata-aware (the source's nodata and NaN are left out), with no
// vertical datum shift (heights keep their unit). The band's scale and offset are applied (values, not
// stored numbers). CV_64F; NaN where the source has no data.
cv::Mat warp_band_onto(const std::string& path, const GeoRaster& grid, const std::string& resampling = "bilinear");
// Writes a (compressed, tiled) GeoTIFF atomically. All bands must share size and depth.
void write_geotiff(const std::string& path, const GeoRaster& raster);
// One GDAL VRT over `rasters` (in one CRS), as gdalbuildvrt makes it: each source drawn through its
// own mask or alpha (so a photo's uncovered pixels do not hide another's), later ones on top; the
// sources are referenced relative to the VRT where they are below its folder. Written atomically.
void write_mosaic_vrt(const std::string& vrt_path, const std::vector<std::string>& rasters);

}  // namespace skyreg::io
