#include "skyreg/io/geotiff.hpp"

#include <memory>

#include "gdal_api.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

using detail::gdal;
using detail::gdal_error;

namespace {
GDALDataType gdal_type(int depth) {
  switch (depth) {
    case CV_8U: return GDT_Byte;
    case CV_16U: return GDT_UInt16;
    case CV_16S: return GDT_Int16;
    case CV_32S: return GDT_Int32;
    case CV_32F: return GDT_Float32;
    case CV_64F: return GDT_Float64;
  }
  fail("unsupported raster depth for GeoTIFF");
}

int cv_depth(GDALDataType t) {
  switch (t) {
    case GDT_Byte: return CV_8U;
    case GDT_UInt16: return CV_16U;
    case GDT_Int16: return CV_16S;
    case GDT_Int32: return CV_32S;
    case GDT_Float32: return CV_32F;
    default: return CV_64F;  // anything else is widened to double
  }
}

struct Dataset {  // closes on scope exit
  GDALDatasetH h = nullptr;
  ~Dataset() {
    if (h) gdal().GDALClose(h);
  }
};
}  // namespace

cv::Point2d GeoRaster::pixel_center_to_crs(double u, double v) const {
  const auto& g = geotransform;
  const double c = u + 0.5, r = v + 0.5;
  return {g[0] + c * g[1] + r * g[2], g[3] + c * g[4] + r * g[5]};
}

cv::Point2d GeoRaster::crs_to_pixel_center(double x, double y) const {
  const auto& g = geotransform;
  const double det = g[1] * g[5] - g[2] * g[4];
  const double dx = x - g[0], dy = y - g[3];
  const double c = (g[5] * dx - g[2] * dy) / det, r = (-g[4] * dx + g[1] * dy) / det;
  return {c - 0.5, r - 0.5};
}

GeoRaster read_georaster(const std::string& path, bool read_pixels) {
  if (!detail::is_in_memory(path) && !path_exists(path)) fail(path, "no such file");
  const auto& g = gdal();
  g.CPLErrorReset();
  Dataset ds{g.GDALOpenEx(path.c_str(), GDAL_OF_RASTER | GDAL_OF_READONLY, nullptr, nullptr, nullptr)};
  if (!ds.h) fail(path, "not a readable raster: " + gdal_error(g));
  GeoRaster r;
  r.width = g.GDALGetRasterXSize(ds.h);
  r.height = g.GDALGetRasterYSize(ds.h);
  const int count = g.GDALGetRasterCount(ds.h);
  if (r.width <= 0 || r.height <= 0 || count <= 0) fail(path, "raster has no pixels or no bands");
  r.has_geotransform = g.GDALGetGeoTransform(ds.h, r.geotransform.data()) == CE_None;
  if (OGRSpatialReferenceH srs = g.GDALGetSpatialRef(ds.h)) {
    char* wkt = nullptr;
    if (g.OSRExportToWkt(srs, &wkt) == OGRERR_NONE && wkt) r.crs_wkt = wkt;
    g.VSIFree(wkt);
  }
  for (int b = 1; b <= count; ++b) {
    GDALRasterBandH band = g.GDALGetRasterBand(ds.h, b);
    const int depth = cv_depth(g.GDALGetRasterDataType(band));
    if (read_pixels) {
      cv::Mat m(r.height, r.width, CV_MAKETYPE(depth, 1));
      if (g.GDALRasterIO(band, GF_Read, 0, 0, r.width, r.height, m.data, r.width, r.height, gdal_type(depth), 0, 0) !=
          CE_None)
        fail(path, "cannot read band " + std::to_string(b) + ": " + gdal_error(g));
      r.bands.push_back(m);
    }
    const char* desc = g.GDALGetDescription(band);
    r.band_names.emplace_back(desc ? desc : "");
    int has_nodata = 0;
    const double nd = g.GDALGetRasterNoDataValue(band, &has_nodata);
    if (has_nodata && b == 1) r.nodata = nd;
  }
  return r;
}

GeoRaster read_georeferenced(const std::string& path, bool read_pixels) {
  GeoRaster r = read_georaster(path, read_pixels);
  if (!r.has_geotransform || r.crs_wkt.empty())
    fail(path, std::string("has no georeferencing (") + (r.has_geotransform ? "no CRS" : "no geotransform") + ")");
  return r;
}

namespace detail {
// Writes `r` with the named GDAL driver: directly for drivers that create files (GTiff), through an
// in-memory copy for those that only copy (PNG, JPEG).
void write_with_driver(const std::string& path, const std::string& tmp, const GeoRaster& r, const char* driver,
                       char** options) {
  const auto& g = gdal();
  GDALDriverH drv = g.GDALGetDriverByName(driver);
  if (!drv) fail(path, std::string("GDAL has no ") + driver + " driver");
  const bool direct = std::string(driver) == "GTiff";
  GDALDriverH create_drv = direct ? drv : g.GDALGetDriverByName("MEM");
  g.CPLErrorReset();
  Dataset ds{g.GDALCreate(create_drv, direct ? tmp.c_str() : "", r.width, r.height, int(r.bands.size()),
                          gdal_type(r.bands[0].depth()), direct ? options : nullptr)};
  if (!ds.h) fail(path, std::string("cannot create ") + driver + " file: " + gdal_error(g));
  if (r.has_geotransform) {
    auto gt = r.geotransform;
    g.GDALSetGeoTransform(ds.h, gt.data());
  }
  if (!r.crs_wkt.empty()) {
    OGRSpatialReferenceH srs = g.OSRNewSpatialReference(nullptr);
    const bool ok = g.OSRSetFromUserInput(srs, r.crs_wkt.c_str()) == OGRERR_NONE;
    if (ok) {
      g.OSRSetAxisMappingStrategy(srs, OAMS_TRADITIONAL_GIS_ORDER);
      g.GDALSetSpatialRef(ds.h, srs);
    }
    g.OSRDestroySpatialReference(srs);
    if (!ok) fail(path, "CRS not understood: " + r.crs_wkt.substr(0, 60));
  }
  for (size_t b = 0; b < r.bands.size(); ++b) {
    GDALRasterBandH band = g.GDALGetRasterBand(ds.h, int(b) + 1);
    cv::Mat m = r.bands[b].isContinuous() ? r.bands[b] : r.bands[b].clone();
    if (g.GDALRasterIO(band, GF_Write, 0, 0, r.width, r.height, m.data, r.width, r.height, gdal_type(m.depth()), 0,
                       0) != CE_None)
      fail(path, "cannot write band: " + gdal_error(g));
    if (b < r.band_names.size() && !r.band_names[b].empty()) g.GDALSetDescription(band, r.band_names[b].c_str());
    if (r.nodata) g.GDALSetRasterNoDataValue(band, *r.nodata);
  }
  if (!direct) {
    GDALDatasetH copy = g.GDALCreateCopy(drv, tmp.c_str(), ds.h, FALSE, options, nullptr, nullptr);
    if (!copy) fail(path, std::string("cannot write ") + driver + " file: " + gdal_error(g));
    g.GDALClose(copy);
  }
  // Close before checking: the last tiles and the directory are written at close (disk full shows here).
  g.GDALClose(ds.h);
  ds.h = nullptr;
  if (g.CPLGetLastErrorType() == CE_Failure) fail(path, std::string(driver) + " write failed: " + gdal_error(g));
}
}  // namespace detail

void write_geotiff(const std::string& path, const GeoRaster& r) {
  if (r.bands.empty()) fail(path, "refusing to write a raster without bands");
  for (const auto& b : r.bands)
    if (b.rows != r.height || b.cols != r.width || b.channels() != 1 || b.depth() != r.bands[0].depth())
      fail(path, "all bands must be single-channel, of one depth and of the raster's size");
  const auto& g = gdal();
  char** opts = nullptr;
  opts = g.CSLSetNameValue(opts, "COMPRESS", "DEFLATE");
  opts = g.CSLSetNameValue(opts, "TILED", "YES");
  opts = g.CSLSetNameValue(opts, "BIGTIFF", "IF_SAFER");
  if (r.bands.size() == 3 && r.bands[0].depth() == CV_8U) opts = g.CSLSetNameValue(opts, "PHOTOMETRIC", "RGB");
  try {
    write_atomically(path, [&](const std::string& tmp) { detail::write_with_driver(path, tmp, r, "GTiff", opts); });
  } catch (...) {
    g.CSLDestroy(opts);
    throw;
  }
  g.CSLDestroy(opts);
}

}  // namespace skyreg::io
