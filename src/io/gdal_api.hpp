#pragma once
// GDAL, loaded on first use. Linking GDAL (and OpenCV's imgcodecs, which links GDAL, DICOM and HEIF
// libraries) made every skyreg command spend 0.12 s in the dynamic loader and in static
// initialisers (measured: 348M instructions before main); loading it with dlopen only when a raster
// is read or written keeps the other commands at 0.03 s. Only GDAL's C API is used: it never throws,
// so nothing crosses the library boundary but plain values. Internal to the io module.
#include <cpl_error.h>
#include <cpl_string.h>
#include <cpl_vsi.h>
#include <gdal.h>
#include <gdal_utils.h>
#include <ogr_api.h>
#include <ogr_srs_api.h>

#define SKYREG_GDAL_FUNCTIONS(X)                                                                          \
  X(GDALAllRegister) X(GDALOpenEx) X(GDALClose) X(GDALGetRasterXSize) X(GDALGetRasterYSize)            \
  X(GDALGetRasterCount) X(GDALGetGeoTransform) X(GDALSetGeoTransform) X(GDALGetSpatialRef)             \
  X(GDALSetSpatialRef) X(GDALGetRasterBand) X(GDALGetRasterDataType) X(GDALRasterIO)                   \
  X(GDALGetDescription) X(GDALSetDescription) X(GDALGetRasterNoDataValue) X(GDALSetRasterNoDataValue)  \
  X(GDALGetDriverByName) X(GDALCreate) X(GDALCreateCopy) X(GDALFlushCache) X(OSRNewSpatialReference)    \
  X(OSRDestroySpatialReference) X(OSRSetFromUserInput) X(OSRSetAxisMappingStrategy) X(OSRExportToWkt)   \
  X(VSIFree) X(VSIUnlink) X(CPLSetErrorHandler) X(CPLQuietErrorHandler) X(CPLErrorReset) X(CPLGetLastErrorMsg)       \
  X(CPLGetLastErrorType) X(CSLSetNameValue) X(CSLDestroy) X(CSLAddString) X(GDALRasterIOEx)               \
  X(GDALGetOverviewCount) X(GDALGetRasterUnitType) X(GDALGetBlockSize) X(GDALGetDatasetDriver)         \
  X(GDALGetDriverShortName) X(GDALWarp) X(GDALWarpAppOptionsNew) X(GDALWarpAppOptionsFree)             \
  X(OSRExportToWktEx) X(GDALSetRasterUnitType) X(GDALFillRaster) X(GDALGetRasterColorInterpretation) \
  X(GDALSetMetadataItem) X(GDALGetRasterScale) X(GDALGetRasterOffset) X(GDALGetRasterColorTable)         \
  X(GDALGetColorEntryCount) X(GDALGetColorEntry) X(GDALGetPaletteInterpretation) X(GDALGetGCPCount)    \
  X(GDALGetMetadata) X(CPLSetConfigOption) X(OGR_G_CreateFromWkt) X(OGR_G_DestroyGeometry) X(OGR_G_IsValid) \
  X(OGR_G_MakeValidEx) X(OGR_G_ExportToJsonEx) X(GDALGetMaskFlags) X(GDALGetMaskBand) X(GDALGetMetadataItem) \
  X(GDALBuildVRT) X(GDALBuildVRTOptionsNew) X(GDALBuildVRTOptionsFree)

namespace skyreg::io::detail {

struct GdalApi {
#define SKYREG_GDAL_POINTER(name) decltype(&::name) name = nullptr;
  SKYREG_GDAL_FUNCTIONS(SKYREG_GDAL_POINTER)
#undef SKYREG_GDAL_POINTER
};

// Loads GDAL once (thread-safe), registers its drivers and silences its own error printing (errors
// reach users through skyreg::Error). Throws skyreg::Error when GDAL cannot be loaded.
const GdalApi& gdal();
// GDAL's last error message, or a generic one.
std::string gdal_error(const GdalApi& g);
// A GDAL in-memory file (/vsimem/...): not on the file system, so not checked there.
inline bool is_in_memory(const std::string& path) { return path.rfind("/vsimem/", 0) == 0; }
// A name GDAL resolves itself, not a file's path: a virtual file system (/vsizip/, /vsicurl/, ...) or a
// driver's prefix (NETCDF:file:var, HDF5:..., GPKG:file:table, vrt://...). Not checked on the file system.
bool is_gdal_name(const std::string& path);

}  // namespace skyreg::io::detail
