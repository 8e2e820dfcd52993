#include "skyreg/io/geotiff.hpp"

#include <cpl_conv.h>
#include <cpl_error.h>
#include <gdal_priv.h>

#include <memory>
#include <mutex>

#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"

namespace skyreg::io {

namespace {
void init_gdal() {
  static std::once_flag once;
  std::call_once(once, [] {
    GDALAllRegister();
    CPLSetErrorHandler(CPLQuietErrorHandler);  // errors reach the user through our exceptions
  });
}

std::string last_gdal_error() {
  const char* m = CPLGetLastErrorMsg();
  return (m && *m) ? m : "unknown GDAL error";
}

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

struct DatasetCloser {
  void operator()(GDALDataset* d) const { GDALClose(d); }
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

GeoRaster read_georaster(const std::string& path) {
  init_gdal();
  if (!path_exists(path)) fail(path, "no such file");
  CPLErrorReset();
  std::unique_ptr<GDALDataset, DatasetCloser> ds(
      static_cast<GDALDataset*>(GDALOpenEx(path.c_str(), GDAL_OF_RASTER | GDAL_OF_READONLY, nullptr, nullptr, nullptr)));
  if (!ds) fail(path, "not a readable raster: " + last_gdal_error());
  GeoRaster r;
  r.width = ds->GetRasterXSize();
  r.height = ds->GetRasterYSize();
  if (r.width <= 0 || r.height <= 0 || ds->GetRasterCount() <= 0) fail(path, "raster has no pixels or no bands");
  r.has_geotransform = ds->GetGeoTransform(r.geotransform.data()) == CE_None;
  if (const OGRSpatialReference* srs = ds->GetSpatialRef()) {
    char* wkt = nullptr;
    if (srs->exportToWkt(&wkt) == OGRERR_NONE && wkt) r.crs_wkt = wkt;
    CPLFree(wkt);
  }
  for (int b = 1; b <= ds->GetRasterCount(); ++b) {
    GDALRasterBand* band = ds->GetRasterBand(b);
    const int depth = cv_depth(band->GetRasterDataType());
    cv::Mat m(r.height, r.width, CV_MAKETYPE(depth, 1));
    const GDALDataType t = depth == CV_64F ? GDT_Float64 : band->GetRasterDataType();
    if (band->RasterIO(GF_Read, 0, 0, r.width, r.height, m.data, r.width, r.height, t, 0, 0) != CE_None)
      fail(path, "cannot read band " + std::to_string(b) + ": " + last_gdal_error());
    r.bands.push_back(m);
    const char* desc = band->GetDescription();
    r.band_names.emplace_back(desc ? desc : "");
    int has_nodata = 0;
    const double nd = band->GetNoDataValue(&has_nodata);
    if (has_nodata && b == 1) r.nodata = nd;
  }
  return r;
}

GeoRaster read_georeferenced(const std::string& path) {
  GeoRaster r = read_georaster(path);
  if (!r.has_geotransform || r.crs_wkt.empty())
    fail(path, std::string("has no georeferencing (") + (r.has_geotransform ? "no CRS" : "no geotransform") + ")");
  return r;
}

void write_geotiff(const std::string& path, const GeoRaster& r) {
  init_gdal();
  if (r.bands.empty()) fail(path, "refusing to write a raster without bands");
  for (const auto& b : r.bands)
    if (b.rows != r.height || b.cols != r.width || b.channels() != 1 || b.depth() != r.bands[0].depth())
      fail(path, "all bands must be single-channel, of one depth and of the raster's size");
  write_atomically(path, [&](const std::string& tmp) {
    GDALDriver* drv = GetGDALDriverManager()->GetDriverByName("GTiff");
    if (!drv) fail(path, "GDAL has no GTiff driver");
    char** opts = nullptr;
    opts = CSLSetNameValue(opts, "COMPRESS", "DEFLATE");
    opts = CSLSetNameValue(opts, "TILED", "YES");
    if (r.bands.size() > 1 && r.bands[0].depth() == CV_8U) opts = CSLSetNameValue(opts, "PHOTOMETRIC",
                                                                                  r.bands.size() == 3 ? "RGB" : "MINISBLACK");
    opts = CSLSetNameValue(opts, "BIGTIFF", "IF_SAFER");
    CPLErrorReset();
    std::unique_ptr<GDALDataset, DatasetCloser> ds(drv->Create(tmp.c_str(), r.width, r.height, int(r.bands.size()),
                                                               gdal_type(r.bands[0].depth()), opts));
    CSLDestroy(opts);
    if (!ds) fail(path, "cannot create GeoTIFF: " + last_gdal_error());
    if (r.has_geotransform) {
      auto g = r.geotransform;
      ds->SetGeoTransform(g.data());
    }
    if (!r.crs_wkt.empty()) {
      OGRSpatialReference srs;
      if (srs.SetFromUserInput(r.crs_wkt.c_str()) != OGRERR_NONE) fail(path, "CRS not understood: " + r.crs_wkt.substr(0, 60));
      srs.SetAxisMappingStrategy(OAMS_TRADITIONAL_GIS_ORDER);
      ds->SetSpatialRef(&srs);
    }
    for (size_t b = 0; b < r.bands.size(); ++b) {
      GDALRasterBand* band = ds->GetRasterBand(int(b) + 1);
      cv::Mat m = r.bands[b].isContinuous() ? r.bands[b] : r.bands[b].clone();
      if (band->RasterIO(GF_Write, 0, 0, r.width, r.height, m.data, r.width, r.height, gdal_type(m.depth()), 0, 0) !=
          CE_None)
        fail(path, "cannot write band: " + last_gdal_error());
      if (b < r.band_names.size() && !r.band_names[b].empty()) band->SetDescription(r.band_names[b].c_str());
      if (r.nodata) band->SetNoDataValue(*r.nodata);
    }
    ds.reset();  // flush and close before the rename
    if (CPLGetLastErrorType() == CE_Failure) fail(path, "GeoTIFF write failed: " + last_gdal_error());
  });
}

}  // namespace skyreg::io
