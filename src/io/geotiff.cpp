#include "skyreg/io/geotiff.hpp"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <fstream>
#include <cstring>
#include <memory>
#include <optional>
#include <tuple>
#include <utility>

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
  Dataset() = default;
  explicit Dataset(GDALDatasetH x) : h(x) {}
  Dataset(Dataset&& o) noexcept : h(o.h) { o.h = nullptr; }
  Dataset(const Dataset&) = delete;
  Dataset& operator=(const Dataset&) = delete;
  Dataset& operator=(Dataset&& o) noexcept {
    std::swap(h, o.h);
    return *this;
  }
  ~Dataset() {
    if (h) gdal().GDALClose(h);
  }
};

// Sets a dataset's CRS from WKT, "EPSG:n" or a PROJ string (GIS axis order, as the geotransform);
// false when GDAL does not understand it.
bool set_crs(GDALDatasetH ds, const std::string& crs) {
  const auto& g = gdal();
  OGRSpatialReferenceH srs = g.OSRNewSpatialReference(nullptr);
  const bool ok = g.OSRSetFromUserInput(srs, crs.c_str()) == OGRERR_NONE;
  if (ok) {
    g.OSRSetAxisMappingStrategy(srs, OAMS_TRADITIONAL_GIS_ORDER);
    g.GDALSetSpatialRef(ds, srs);
  }
  g.OSRDestroySpatialReference(srs);
  return ok;
}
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

namespace detail {
bool is_gdal_name(const std::string& path) {
  if (path.rfind("/vsi", 0) == 0 || path.rfind("vrt://", 0) == 0) return true;
  // DRIVER:... (upper-case letters, digits, '_'), not a Windows drive letter
  const size_t colon = path.find(':');
  if (colon == std::string::npos || colon < 2) return false;
  for (size_t i = 0; i < colon; ++i)
    if (!(std::isupper(static_cast<unsigned char>(path[i])) || std::isdigit(static_cast<unsigned char>(path[i])) ||
          path[i] == '_'))
      return false;
  return true;
}
}  // namespace detail

namespace {
// A band's scale and offset (value = stored * scale + offset), refused when unusable.
std::pair<double, double> scale_and_offset(const std::string& path, GDALRasterBandH band) {
  const auto& g = gdal();
  const double scale = g.GDALGetRasterScale(band, nullptr), offset = g.GDALGetRasterOffset(band, nullptr);
  if (!(std::isfinite(scale) && scale != 0 && std::isfinite(offset)))
    fail(path, "band 1 has an unusable scale/offset (" + std::to_string(scale) + ", " + std::to_string(offset) + ")");
  return {scale, offset};
}

Dataset open_raster(const std::string& path) {
  if (!detail::is_in_memory(path) && !detail::is_gdal_name(path) && !path_exists(path)) fail(path, "no such file");
  const auto& g = gdal();
  g.CPLErrorReset();
  Dataset ds{g.GDALOpenEx(path.c_str(), GDAL_OF_RASTER | GDAL_OF_READONLY, nullptr, nullptr, nullptr)};
  if (!ds.h) fail(path, "not a readable raster: " + gdal_error(g));
  return ds;
}

// The band has a mask of the file's own (an internal or .msk mask), not one GDAL derives from nodata
// or an alpha band, nor "all valid".
bool has_own_mask(GDALRasterBandH band) {
  const int flags = gdal().GDALGetMaskFlags(band);
  return (flags & GMF_PER_DATASET) && !(flags & (GMF_ALPHA | GMF_NODATA | GMF_ALL_VALID));
}

// Which bands are red, green and blue: by GDAL's colour interpretation when it names all three, else
// by the bands' names (a five-band multispectral mosaic is often blue, green, red, red edge, near
// infrared), else the first three; band 1 alone for a grey tile (with or without alpha).
void find_colour_bands(GDALDatasetH ds, GeoRaster& r) {
  const auto& g = gdal();
  if (r.palette) {
    r.rgb_bands = {0, 1, 2};
    r.rgb_from = "colour table";
    return;
  }
  const int count = g.GDALGetRasterCount(ds);
  const int colours = count - (r.alpha_band > 0 && r.alpha_band <= count ? 1 : 0);
  if (colours < 3) {
    r.rgb_bands = {0, 0, 0};
    r.rgb_from = "grey";
    return;
  }
  std::array<int, 3> by_interp{-1, -1, -1}, by_name{-1, -1, -1};
  for (int b = 0; b < count; ++b) {
    GDALRasterBandH band = g.GDALGetRasterBand(ds, b + 1);
    const GDALColorInterp ci = g.GDALGetRasterColorInterpretation(band);
    const int k = ci == GCI_RedBand ? 0 : ci == GCI_GreenBand ? 1 : ci == GCI_BlueBand ? 2 : -1;
    if (k >= 0 && by_interp[size_t(k)] < 0) by_interp[size_t(k)] = b;
    const std::string name = lower_case(r.band_names[size_t(b)]);
    if (name.find("edge") != std::string::npos) continue;  // red edge is not red
    for (int c = 0; c < 3; ++c) {
      const std::string colour = c == 0 ? "red" : c == 1 ? "green" : "blue";
      if (name.rfind(colour, 0) == 0 && (name.size() == colour.size() || !std::isalpha(static_cast<unsigned char>(name[colour.size()]))) &&
          by_name[size_t(c)] < 0)
        by_name[size_t(c)] = b;
    }
  }
  const auto all = [](const std::array<int, 3>& a) { return a[0] >= 0 && a[1] >= 0 && a[2] >= 0; };
  if (all(by_interp)) {
    r.rgb_bands = by_interp;
    r.rgb_from = "colour interpretation";
  } else if (all(by_name)) {
    r.rgb_bands = by_name;
    r.rgb_from = "band names";
  } else {
    r.rgb_bands = {0, 1, 2};
    r.rgb_from = "first three";
  }
}

// Size, georeferencing, band names, nodata, unit, overviews and driver: no pixels.
GeoRaster read_header(const std::string& path, GDALDatasetH ds) {
  const auto& g = gdal();
  GeoRaster r;
  r.width = g.GDALGetRasterXSize(ds);
  r.height = g.GDALGetRasterYSize(ds);
  const int count = g.GDALGetRasterCount(ds);
  if (r.width <= 0 || r.height <= 0 || count <= 0) fail(path, "raster has no pixels or no bands");
  r.has_geotransform = g.GDALGetGeoTransform(ds, r.geotransform.data()) == CE_None;
  if (OGRSpatialReferenceH srs = g.GDALGetSpatialRef(ds)) {
    // WKT2 keeps what WKT1 cannot say (datum ensembles, some compound and bound CRSs); WKT1 if not.
    const char* const wkt2[] = {"FORMAT=WKT2_2019", nullptr};
    char* wkt = nullptr;
    if (g.OSRExportToWktEx(srs, &wkt, wkt2) != OGRERR_NONE || !wkt) {
      g.VSIFree(wkt);
      wkt = nullptr;
      if (g.OSRExportToWkt(srs, &wkt) != OGRERR_NONE) {
        g.VSIFree(wkt);
        wkt = nullptr;
      }
    }
    if (wkt) r.crs_wkt = wkt;
    g.VSIFree(wkt);
  }
  if (GDALDriverH d = g.GDALGetDatasetDriver(ds)) {
    const char* n = g.GDALGetDriverShortName(d);
    r.driver = n ? n : "";
  }
  for (int b = 1; b <= count; ++b) {
    GDALRasterBandH band = g.GDALGetRasterBand(ds, b);
    const char* desc = g.GDALGetDescription(band);
    r.band_names.emplace_back(desc ? desc : "");
    if (g.GDALGetRasterColorInterpretation(band) == GCI_AlphaBand && !r.alpha_band) r.alpha_band = b;
    if (b != 1) continue;
    std::tie(r.scale, r.offset) = scale_and_offset(path, band);
    if (count == 1 && g.GDALGetRasterColorInterpretation(band) == GCI_PaletteIndex) {
      GDALColorTableH table = g.GDALGetRasterColorTable(band);
      if (table && g.GDALGetPaletteInterpretation(table) != GPI_RGB)
        fail(path, "has a colour table that is not RGB (CMYK, HLS or grey); expand it first, e.g. gdal_translate -expand rgb");
      if (table) r.palette = true;
    }
    int has_nodata = 0;
    const double nd = g.GDALGetRasterNoDataValue(band, &has_nodata);
    if (has_nodata) r.nodata = nd;
    const char* unit = g.GDALGetRasterUnitType(band);
    r.unit = unit ? unit : "";
    r.overviews = g.GDALGetOverviewCount(band);
    g.GDALGetBlockSize(band, &r.block_width, &r.block_height);
  }
  if (!r.alpha_band && has_own_mask(g.GDALGetRasterBand(ds, 1))) {
    r.mask_band = true;
    if (!r.palette) {  // a colour table's goes into the alpha band its colours are read with
      r.band_names.emplace_back("mask");
      r.alpha_band = int(r.band_names.size());
    }
  }
  find_colour_bands(ds, r);
  r.gcp_count = g.GDALGetGCPCount(ds);
  char** rpc = g.GDALGetMetadata(ds, "RPC");
  r.has_rpc = rpc && rpc[0];
  if (r.palette) {  // read as the table's colours and their alpha (the nodata index transparent)
    r.band_names = {"red", "green", "blue", "alpha"};
    r.alpha_band = 4;
  }
  return r;
}

// Colour-table indices (any integer type) as the table's red, green, blue and alpha (CV_8U each). The
// nodata index, and an index past the table's end, are transparent black.
std::vector<cv::Mat> expand_palette(GDALRasterBandH band, const cv::Mat& index, const std::optional<double>& nodata) {
  const auto& g = gdal();
  GDALColorTableH table = g.GDALGetRasterColorTable(band);
  const int n = g.GDALGetColorEntryCount(table);
  std::vector<std::array<uint8_t, 4>> lut(size_t(std::max(n, 0)));
  for (int k = 0; k < n; ++k)
    if (const GDALColorEntry* e = g.GDALGetColorEntry(table, k))
      lut[size_t(k)] = {uint8_t(std::clamp<int>(e->c1, 0, 255)), uint8_t(std::clamp<int>(e->c2, 0, 255)),
                        uint8_t(std::clamp<int>(e->c3, 0, 255)), uint8_t(std::clamp<int>(e->c4, 0, 255))};
  cv::Mat idx;
  index.convertTo(idx, CV_32S);
  std::vector<cv::Mat> out(4);
  for (auto& m : out) m = cv::Mat(index.rows, index.cols, CV_8U, cv::Scalar(0));
  for (int y = 0; y < idx.rows; ++y)
    for (int x = 0; x < idx.cols; ++x) {
      const int k = idx.at<int32_t>(y, x);
      if (k < 0 || k >= n || (nodata && double(k) == *nodata)) continue;
      for (size_t c = 0; c < 4; ++c) out[c].at<uint8_t>(y, x) = lut[size_t(k)][c];
    }
  return out;
}

// Every band's pixels [x0, x0 + w) x [y0, y0 + h) into out_w x out_h (averaged when smaller).
void read_bands(const std::string& path, GDALDatasetH ds, int x0, int y0, int w, int h, int out_w, int out_h,
                GeoRaster& r) {
  const auto& g = gdal();
  const int stored = r.palette ? 1 : int(r.band_names.size()) - (r.mask_band ? 1 : 0);
  const auto read_mask = [&] {
    GDALRasterBandH mask = g.GDALGetMaskBand(g.GDALGetRasterBand(ds, 1));
    cv::Mat m(out_h, out_w, CV_8U);
    GDALRasterIOExtraArg extra;
    INIT_RASTERIO_EXTRA_ARG(extra);
    extra.eResampleAlg = out_w == w && out_h == h ? GRIORA_NearestNeighbour : GRIORA_Average;
    if (g.GDALRasterIOEx(mask, GF_Read, x0, y0, w, h, m.data, out_w, out_h, GDT_Byte, 0, 0, &extra) != CE_None)
      fail(path, "cannot read its mask: " + gdal_error(g));
    // A smaller read averages the mask: a pixel partly outside it blends in the black it hides, so
    // only pixels wholly inside have imagery.
    return cv::Mat(m == 255);
  };
  for (int b = 1; b <= stored; ++b) {
    GDALRasterBandH band = g.GDALGetRasterBand(ds, b);
    const int depth = cv_depth(g.GDALGetRasterDataType(band));
    cv::Mat m(out_h, out_w, CV_MAKETYPE(depth, 1));
    GDALRasterIOExtraArg extra;
    INIT_RASTERIO_EXTRA_ARG(extra);
    // Indices are not averaged: a smaller read of a palette takes the nearest pixel.
    extra.eResampleAlg = (out_w == w && out_h == h) || r.palette ? GRIORA_NearestNeighbour : GRIORA_Average;
    if (g.GDALRasterIOEx(band, GF_Read, x0, y0, w, h, m.data, out_w, out_h, gdal_type(depth), 0, 0, &extra) != CE_None)
      fail(path, "cannot read band " + std::to_string(b) + ": " + gdal_error(g));
    if (r.palette) {
      r.bands = expand_palette(band, m, r.nodata);
      r.nodata.reset();  // an index, now the alpha band's 0
      if (r.mask_band) r.bands[3].setTo(0, read_mask() == 0);
      return;
    }
    r.bands.push_back(m);
  }
  if (r.mask_band) r.bands.push_back(read_mask());
}
}  // namespace

cv::Mat no_data(const cv::Mat& band, const std::optional<double>& nodata) {
  cv::Mat out(band.rows, band.cols, CV_8U, cv::Scalar(0));
  const bool is_float = band.depth() == CV_32F || band.depth() == CV_64F;
  if (!is_float && (!nodata || std::isnan(*nodata))) return out;
  // As the band stores it: a Float32 band's -9999.9 is float(-9999.9), not the double.
  const double nd = !nodata ? 0 : band.depth() == CV_32F ? double(float(*nodata)) : *nodata;
  cv::Mat d;
  band.convertTo(d, CV_64F);
  // Element by element: OpenCV's vectorised compare does not see NaN as unequal to itself.
  for (int y = 0; y < d.rows; ++y) {
    const double* row = d.ptr<double>(y);
    uint8_t* o = out.ptr<uint8_t>(y);
    for (int x = 0; x < d.cols; ++x)
      if (!std::isfinite(row[x]) || (nodata && row[x] == nd)) o[x] = 255;
  }
  return out;
}

cv::Mat imagery_mask(const GeoRaster& r) {
  if (r.bands.empty()) fail("imagery_mask: the raster's pixels were not read");
  cv::Mat none(r.height, r.width, CV_8U, cv::Scalar(255));  // no band has data
  bool any_colour = false;
  for (size_t b = 0; b < r.bands.size(); ++b) {
    if (int(b) + 1 == r.alpha_band) continue;
    none &= no_data(r.bands[b], r.nodata);
    any_colour = true;
  }
  cv::Mat m = any_colour ? cv::Mat(none == 0) : cv::Mat(r.height, r.width, CV_8U, cv::Scalar(255));
  if (const cv::Mat opaque = opaque_mask(r); !opaque.empty()) m &= opaque;
  return m;
}

cv::Mat opaque_mask(const GeoRaster& r) {
  cv::Mat opaque;
  if (r.alpha_band > 0 && size_t(r.alpha_band) <= r.bands.size())
    cv::compare(r.bands[size_t(r.alpha_band - 1)], cv::Scalar(0), opaque, cv::CMP_GT);
  return opaque;
}

bool is_tiff_file(const std::string& path) {
  char magic[4] = {0, 0, 0, 0};
  std::ifstream(path, std::ios::binary).read(magic, 4);
  return std::memcmp(magic, "II*", 4) == 0 || std::memcmp(magic, "MM\0*", 4) == 0 || std::memcmp(magic, "II+", 4) == 0 ||
         std::memcmp(magic, "MM\0+", 4) == 0;
}

std::string read_metadata_item(const std::string& path, const std::string& key) {
  Dataset ds = open_raster(path);
  const char* v = gdal().GDALGetMetadataItem(ds.h, key.c_str(), nullptr);
  return v ? v : "";
}

GeoRaster read_georaster(const std::string& path, bool read_pixels) {
  Dataset ds = open_raster(path);
  GeoRaster r = read_header(path, ds.h);
  if (read_pixels) read_bands(path, ds.h, 0, 0, r.width, r.height, r.width, r.height, r);
  return r;
}

GeoRaster read_georaster_window(const std::string& path, int x0, int y0, int w, int h, int out_w, int out_h) {
  Dataset ds = open_raster(path);
  GeoRaster r = read_header(path, ds.h);
  if (w <= 0 || h <= 0 || out_w <= 0 || out_h <= 0 || x0 < 0 || y0 < 0 || x0 + w > r.width || y0 + h > r.height)
    fail(path, "window " + std::to_string(w) + "x" + std::to_string(h) + " at (" + std::to_string(x0) + ", " +
                   std::to_string(y0) + ") is not inside the " + std::to_string(r.width) + "x" +
                   std::to_string(r.height) + " raster");
  const auto gt = r.geotransform;
  const double sx = double(w) / out_w, sy = double(h) / out_h;
  r.geotransform = {gt[0] + x0 * gt[1] + y0 * gt[2], gt[1] * sx, gt[2] * sy,
                    gt[3] + x0 * gt[4] + y0 * gt[5], gt[4] * sx, gt[5] * sy};
  r.width = out_w;
  r.height = out_h;
  read_bands(path, ds.h, x0, y0, w, h, out_w, out_h, r);
  return r;
}

namespace {
// Band 1 of `src` warped onto `grid` (NaN where it has no data).
cv::Mat warp_first_band(const std::string& path, GDALDatasetH src, const GeoRaster& grid, const std::string& resampling) {
  const auto& g = gdal();
  GDALDriverH mem = g.GDALGetDriverByName("MEM");
  if (!mem) fail("GDAL has no MEM driver");
  Dataset dst{g.GDALCreate(mem, "", grid.width, grid.height, 1, GDT_Float64, nullptr)};
  if (!dst.h) fail(path, "cannot create the warp's target: " + gdal_error(g));
  auto gt = grid.geotransform;
  g.GDALSetGeoTransform(dst.h, gt.data());
  if (!set_crs(dst.h, grid.crs_wkt)) fail(path, "the target grid's CRS is not understood by GDAL");
  GDALRasterBandH band = g.GDALGetRasterBand(dst.h, 1);
  g.GDALSetRasterNoDataValue(band, std::nan(""));
  // NaN before the warp: where the source does not overlap at all the warper writes nothing.
  if (g.GDALFillRaster(band, std::nan(""), 0) != CE_None) fail(path, "cannot set up the warp's target: " + gdal_error(g));
  char** argv = nullptr;
  for (const char* a : {"-r", resampling.c_str(), "-wo", "INIT_DEST=NO_DATA", "-wo", "NUM_THREADS=ALL_CPUS",
                        "-novshift", "-et", "0"})
    argv = g.CSLAddString(argv, a);
  GDALWarpAppOptions* opts = g.GDALWarpAppOptionsNew(argv, nullptr);
  g.CSLDestroy(argv);
  if (!opts) fail(path, "cannot set up GDAL's warper: " + gdal_error(g));
  g.CPLErrorReset();
  int usage_error = 0;
  GDALDatasetH srcs[] = {src};
  GDALDatasetH out = g.GDALWarp(nullptr, dst.h, 1, srcs, opts, &usage_error);
  g.GDALWarpAppOptionsFree(opts);
  if (!out || usage_error) fail(path, "GDAL could not warp it onto the grid: " + gdal_error(g));
  cv::Mat m(grid.height, grid.width, CV_64F);
  if (g.GDALRasterIO(band, GF_Read, 0, 0, grid.width, grid.height, m.data, grid.width, grid.height, GDT_Float64, 0, 0) !=
      CE_None)
    fail(path, "cannot read the warped band: " + gdal_error(g));
  return m;
}

Dataset open_band(const std::string& path, const char* band) {
  const auto& g = gdal();
  const std::string name = "vrt://" + path + "?bands=" + band;
  g.CPLErrorReset();
  Dataset d{g.GDALOpenEx(name.c_str(), GDAL_OF_RASTER | GDAL_OF_READONLY, nullptr, nullptr, nullptr)};
  if (!d.h) fail(path, std::string("cannot open its ") + (std::string(band) == "mask" ? "mask" : "first band") + ": " + gdal_error(g));
  return d;
}
}  // namespace

cv::Mat warp_band_onto(const std::string& path, const GeoRaster& grid, const std::string& resampling) {
  const auto& g = gdal();
  Dataset src = open_raster(path);
  GDALRasterBandH first = g.GDALGetRasterBand(src.h, 1);
  const auto [scale, offset] = scale_and_offset(path, first);
  const bool own_mask = has_own_mask(first);
  if (grid.width <= 0 || grid.height <= 0 || !grid.has_geotransform || grid.crs_wkt.empty())
    fail(path, "warp_band_onto: the target grid needs a size, a geotransform and a CRS");
  // Band 1 alone (GDAL 3.6's warper has no -srcband).
  if (g.GDALGetRasterCount(src.h) > 1) src = open_band(path, "1");
  cv::Mat m = warp_first_band(path, src.h, grid, resampling);
  if (own_mask) {
    // The warper honours a mask of the file's own only when the band has no nodata value; warped
    // alike, a pixel is kept where every source pixel it was interpolated from is unmasked (255).
    const cv::Mat inside = warp_first_band(path, open_band(path, "mask").h, grid, resampling);
    m.setTo(std::nan(""), ~(inside >= 255 - 1e-6));  // NaN (outside the mask's warp) compares false
  }
  if (scale != 1 || offset != 0) m = m * scale + offset;  // the warper moves stored numbers; NaN stays NaN
  return m;
}

GeoRaster read_georeferenced(const std::string& path, bool read_pixels, const std::string& hint) {
  GeoRaster r = read_georaster(path, read_pixels);
  if (!r.has_geotransform && (r.gcp_count > 0 || r.has_rpc))
    fail(path, std::string("is placed by ") + (r.has_rpc ? "RPCs" : std::to_string(r.gcp_count) + " ground control points") +
                   ", not by a geotransform: orthorectify it onto a grid first, e.g. gdalwarp " +
                   (r.has_rpc ? "-rpc" : "-tps") + " -t_srs EPSG:32616 in.tif ortho.tif");
  if (!r.has_geotransform || r.crs_wkt.empty())
    fail(path, std::string("has no georeferencing (") + (r.has_geotransform ? "no CRS" : "no geotransform") + ")" +
                   (hint.empty() ? "" : ": " + hint));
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
  if (!r.crs_wkt.empty() && !set_crs(ds.h, r.crs_wkt)) fail(path, "CRS not understood: " + r.crs_wkt.substr(0, 60));
  for (const auto& [key, value] : r.metadata) g.GDALSetMetadataItem(ds.h, key.c_str(), value.c_str(), nullptr);
  for (size_t b = 0; b < r.bands.size(); ++b) {
    GDALRasterBandH band = g.GDALGetRasterBand(ds.h, int(b) + 1);
    cv::Mat m = r.bands[b].isContinuous() ? r.bands[b] : r.bands[b].clone();
    if (g.GDALRasterIO(band, GF_Write, 0, 0, r.width, r.height, m.data, r.width, r.height, gdal_type(m.depth()), 0,
                       0) != CE_None)
      fail(path, "cannot write band: " + gdal_error(g));
    if (b < r.band_names.size() && !r.band_names[b].empty()) g.GDALSetDescription(band, r.band_names[b].c_str());
    if (r.nodata) g.GDALSetRasterNoDataValue(band, *r.nodata);
    if (!r.unit.empty()) g.GDALSetRasterUnitType(band, r.unit.c_str());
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
  // Floats (lat/lon/alt, heights) with the floating-point predictor: a 12 Mpx latlon.tif is 127 MB
  // instead of 202 and compresses in a third of the time; tiles are compressed on every core (the
  // same bytes either way).
  if (r.bands[0].depth() == CV_32F || r.bands[0].depth() == CV_64F) opts = g.CSLSetNameValue(opts, "PREDICTOR", "3");
  opts = g.CSLSetNameValue(opts, "NUM_THREADS", "ALL_CPUS");
  try {
    write_atomically(path, [&](const std::string& tmp) { detail::write_with_driver(path, tmp, r, "GTiff", opts); });
  } catch (...) {
    g.CSLDestroy(opts);
    throw;
  }
  g.CSLDestroy(opts);
}

void write_mosaic_vrt(const std::string& vrt_path, const std::vector<std::string>& rasters) {
  if (rasters.empty()) fail(vrt_path, "a mosaic needs at least one raster");
  const auto& g = gdal();
  std::vector<const char*> names;
  for (const std::string& r : rasters) names.push_back(r.c_str());
  write_atomically(vrt_path, [&](const std::string& tmp) {
    char** argv = nullptr;
    for (const char* a : {"-q"}) argv = g.CSLAddString(argv, a);
    GDALBuildVRTOptions* opts = g.GDALBuildVRTOptionsNew(argv, nullptr);
    g.CSLDestroy(argv);
    if (!opts) fail(vrt_path, "cannot set up GDAL's VRT builder: " + gdal_error(g));
    g.CPLErrorReset();
    int usage_error = 0;
    Dataset vrt{g.GDALBuildVRT(tmp.c_str(), int(names.size()), nullptr, names.data(), opts, &usage_error)};
    g.GDALBuildVRTOptionsFree(opts);
    if (!vrt.h || usage_error) fail(vrt_path, "GDAL could not build the mosaic: " + gdal_error(g));
  });
}

}  // namespace skyreg::io
