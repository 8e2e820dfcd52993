#pragma once
// `skyreg build`: benchmarks from real data, like the paper's Urban set. Per reference tile (any
// georeferenced GeoTIFF): a LiDAR surface from the LAS files around it (CGAL mesh, Embree), the tile
// resampled onto a lat/lon grid with its surface altitude, and query cameras (from a file, or the
// urban protocol) with depth and per-pixel lat/lon by ray casting. The layout is `skyreg synth`'s, so
// `register`, `bench` and `eval` read it unchanged:
//   <tile>/reference/{tile.tif, dsm.tif, tile_gps.npz, tile.png}   <tile>/queries/query_NNN.{png,npz}
//   <tile>/scene.json (the tile's record, for resuming)            manifest.json
#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "skyreg/camera/pinhole.hpp"
#include "skyreg/dataset/surface.hpp"
#include "skyreg/io/geotiff.hpp"
#include "skyreg/io/skyreg_formats.hpp"

namespace skyreg::dataset {

// A latitude/longitude box in degrees (no antimeridian crossing).
struct GeoBox {
  double lat_min = 0, lon_min = 0, lat_max = 0, lon_max = 0;
  bool empty() const { return !(lat_max > lat_min && lon_max > lon_min); }
  // Half-open at the maxima, so a point on the edge between two tiles belongs to one of them.
  bool contains(double lat, double lon) const {
    return lat >= lat_min && lat < lat_max && lon >= lon_min && lon < lon_max;
  }
  bool intersects(const GeoBox& o) const {
    return lat_min < o.lat_max && o.lat_min < lat_max && lon_min < o.lon_max && o.lon_min < lon_max;
  }
  GeoBox intersection(const GeoBox& o) const;
  GeoBox expanded(double metres) const;  // grown on every side (negative: shrunk)
};

// The lat/lon box of a georeferenced raster's footprint (its edges sampled through PROJ).
GeoBox raster_bounds(const io::GeoRaster& raster, const std::string& name);

// A reference tile on a regular lat/lon grid, labelled EPSG:4326 like `skyreg synth`'s tiles.
struct GeographicTile {
  cv::Mat bgr;             // 8-bit
  Raster<uint8_t> inside;  // 1 where the source tile has data
  std::array<double, 6> geotransform{};  // {lon_left, dlon, 0, lat_top, 0, -dlat}
  int width() const { return bgr.cols; }
  int height() const { return bgr.rows; }
  double lon(double u) const { return geotransform[0] + (u + 0.5) * geotransform[1]; }  // of a pixel centre
  double lat(double v) const { return geotransform[3] + (v + 0.5) * geotransform[5]; }
};

// The tile resampled through PROJ (bilinear) onto a lat/lon grid over its footprint, or only over
// `crop`. A north-up geographic tile keeps its own grid (pixels are copied, not interpolated); others
// get square pixels of about their own ground size, or `gsd_m` metres when positive (shrunk with area
// averaging first). Bands 1-3 are red, green, blue (one band: grey); 16-bit and float bands are
// stretched to 8 bits between their 0.5 and 99.5 percentiles.
GeographicTile to_geographic_grid(const io::GeoRaster& tile, const std::string& name, const GeoBox* crop = nullptr,
                                  double gsd_m = 0, int threads = 0);

// What the header says about a LAS file, to choose the files around a tile.
struct LasInfo {
  std::string path;
  std::string crs;          // the horizontal CRS used: the file's own, else `crs_if_none`'s
  std::string crs_if_none;  // the user's CRS for files that state none (--las-crs), as given
  double z_unit_m = 0;      // the user's height unit for files that state none (--las-z-unit); 0: none
  bool crs_forced = false;  // crs_if_none over the file's own (--las-crs-force)
  bool z_unit_stated = false;  // the file states its heights' unit (--las-z-unit is not used for it)
  bool crs_given = false;   // the file states none: crs_if_none's is used
  double vertical_unit_m = 1;
  bool vertical_unit_assumed = false;  // the heights' unit is the horizontal CRS's: no vertical one is stated
  GeoBox box;               // of the header's x/y bounds (of the points, when the header's are all zero)
  uint64_t points = 0;
  uint64_t uncounted_records = 0;  // records past the header's count, not read
  bool bounds_from_points = false; // the header's bounds were empty: read from the points
};
// Throws "path: problem" for a corrupt header, or a CRS that is missing or unknown to PROJ.
LasInfo read_las_info(const std::string& path, const std::string& crs_if_none = "", double z_unit_m = 0,
                      bool force = false);

// The surface over `region`: one uniform sample (at most options.max_points) of the points inside
// the region of every file whose bounds meet it, meshed by build_surface_mesh. Throws when no file
// covers the region.
SurfaceMesh region_surface(const std::vector<LasInfo>& las, const GeoBox& region, const geo::EarthModel& earth,
                           const SurfaceOptions& options);

// The highest surface point's height on `earth`, for casting rays from above.
double surface_top_m(const SurfaceMesh& s, const geo::EarthModel& earth);

struct DepthView {
  Raster<double> depth;  // metres along the optical axis (z-depth); NaN where the ray misses
  io::LatLonMap gps;     // of the hit of the ray through each pixel centre; valid where it hits
  size_t hits = 0;
};
// One ray per pixel centre of `cam` (cam2world in ECEF on `earth`) against the surface.
DepthView cast_view(const SurfaceMesh& s, const raycast::Scene& scene, const camera::PinholeCamera& cam,
                    const geo::EarthModel& earth, int threads = 0);
// The surface height under every pixel centre of the grid (rays down the earth model's normal); NaN on a miss.
Raster<double> cast_dsm(const SurfaceMesh& s, const raycast::Scene& scene, const GeographicTile& grid,
                        const geo::EarthModel& earth, int threads = 0);

struct BuildOptions {
  std::vector<std::string> las, tiles;  // files or folders (searched for *.las, *.laz / *.tif, *.tiff)
  std::string cameras;                  // camera file (cameras.hpp); or, when empty, the protocol:
  std::string protocol = "urban";       // `agl_m` above a ground point, `pitch_deg` down, random yaw
  std::string points;                   // CSV of ground points for the protocol; empty: uniform over the tile
  int per_tile = 10;                    // protocol queries per tile
  double agl_m = 100, pitch_deg = 45;
  std::string images;                   // folder of drone images named like the cameras (optional)
  std::string out;
  uint64_t seed = 0;
  int width = 512, height = 384;        // protocol cameras, and file cameras without a size
  int shard_index = 0, shard_count = 1; // tiles i, i + n, ... of the sorted tile list
  size_t max_points = 300000;           // LiDAR points per tile surface (tile + margin)
  double max_edge_m = 20;
  double margin_m = 250;                // LiDAR beyond the tile's edges, so oblique views near them are covered
  double gsd_m = 0;                     // reference pixel size; 0: the tile's own
  std::optional<GeoBox> crop;           // only this part of the tiles
  std::string las_crs;                  // the CRS of LAS files that state none (with its vertical part: their heights' unit)
  std::string las_z_unit;               // m, ft or ftUS: the heights' unit of LAS files that state no vertical unit
  bool las_crs_force = false;           // las_crs for every LAS file, over the CRS it states (a wrong one)
  geo::EarthModel earth = geo::EarthModel::sphere();
  bool compress = true;  // deflated query NPZ files, as published; stored ones are 1.7x larger but written 12x faster
  int threads = 0;
  bool progress = true;
};

struct BuildSkip {
  std::string tile, query, reason;  // query empty: the whole tile
};

struct BuildSummary {
  size_t tiles = 0;           // in this shard
  size_t tiles_complete = 0;  // found complete and left alone
  size_t tiles_rebuilt = 0;   // found built from other inputs (LAS files or the tile changed) and rebuilt
  size_t queries_built = 0, queries_existing = 0;
  std::vector<BuildSkip> skips;  // this run's, with reasons
  std::vector<std::string> notes;  // what was assumed about the inputs, one line each
  uint64_t rays = 0;
  double seconds = 0, surface_seconds = 0;
};

// Writes the dataset. Input errors (no LAS file, a corrupt header, a tile without georeferencing, an
// unknown CRS, a malformed camera file) throw before anything is built; a tile or camera that cannot
// be used is a skip with its reason. Every file is written atomically and a query or tile whose files
// exist is not built again, so a killed run resumes where it stopped.
BuildSummary run_build(const BuildOptions& o);

}  // namespace skyreg::dataset
