#pragma once
// A ray-castable surface from LiDAR points: a 2.5D Delaunay triangulation (CGAL) of one or more
// tiles, with triangles over data gaps (water, occlusion shadows) removed by a maximum edge length.
//
// Vertices are ECEF on an explicit EarthModel, stored relative to `origin_ecef`: Embree works in
// float, and float ECEF coordinates (about 6.4e6 m) are only good to half a metre, while offsets
// from a nearby origin stay sub-millimetre over tens of kilometres. To cast a ray given in ECEF,
// subtract origin_ecef from its origin (directions are unchanged: the axes are ECEF's).
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "skyreg/dataset/las.hpp"
#include "skyreg/geo/earth_model.hpp"
#include "skyreg/raycast/scene.hpp"

namespace skyreg::dataset {

// One tile's points in its own CRS: x, y in visualisation order (easting or longitude first) and
// in `crs`'s own units, z in units of `vertical_unit_m` metres over the file's vertical datum.
struct PointTile {
  std::string crs;
  double vertical_unit_m = 1;
  std::vector<Eigen::Vector3d> xyz;
  std::string name;  // for error messages
  uint64_t dropped = 0;  // points inside the filter's box dropped as noise or withheld (sample_las_files)
};

struct PointFilter {
  bool drop_withheld = true;                   // the LAS "withheld" flag marks points to be ignored
  std::vector<uint8_t> drop_classes{7, 18};    // ASPRS low and high noise
  // Only points whose x, y (the file's CRS units) lie in this box: a tile and its margin, say.
  double x_min = -std::numeric_limits<double>::infinity(), x_max = std::numeric_limits<double>::infinity();
  double y_min = -std::numeric_limits<double>::infinity(), y_max = std::numeric_limits<double>::infinity();
  bool keeps(const LasPoint& p) const;
  bool inside(const LasPoint& p) const;  // the box alone
};

// The points of a LAS file that pass `filter`, in its CRS (`crs_if_none` when it states none).
PointTile point_tile(const LasFile& las, const std::string& name, const PointFilter& filter = {},
                     const std::string& crs_if_none = "");
// The same from a file streamed in chunks, keeping a uniform random sample of at most `max_points`
// (reservoir sampling, deterministic for a seed): memory stays O(max_points) for tiles of any size.
PointTile sample_las_file(const std::string& path, size_t max_points, uint64_t seed = 0,
                          const PointFilter& filter = {}, const std::string& crs_if_none = "");
// One file of a multi-file sample.
struct LasSource {
  std::string path;
  PointFilter filter;
  std::string crs_if_none;
  double z_unit_m = 0;  // the heights' unit (metres) when the file states none; 0: its horizontal unit
  bool crs_force = false;  // crs_if_none over the file's own CRS
};
// The same over several files at once: one reservoir for all their points, so the sample stays
// uniform across files of different densities. One PointTile per source, in order (maybe empty).
std::vector<PointTile> sample_las_files(const std::vector<LasSource>& sources, size_t max_points, uint64_t seed = 0);

struct SurfaceOptions {
  size_t max_points = 300000;  // random subsample of all tiles together to at most this many; 0 = all
  uint64_t seed = 0;           // the subsample depends only on the seed and the inputs
  double max_edge_m = 20.0;    // triangles with a horizontal (local east-north) edge longer than this are dropped
  int threads = 0;             // for the coordinate conversions; 0 = all cores
};

struct SurfaceMesh {
  raycast::TriangleMesh mesh;  // vertices: ECEF minus origin_ecef, metres
  Eigen::Vector3d origin_ecef = Eigen::Vector3d::Zero();
  geo::Geodetic origin;        // origin_ecef as latitude, longitude, height on the earth model
  size_t input_points = 0;     // over all tiles
  size_t used_points = 0;      // after subsampling
  size_t vertices = 0;         // distinct (x, y) positions in the triangulation
  size_t dropped_triangles = 0;

  Eigen::Vector3d to_mesh(const Eigen::Vector3d& ecef) const { return ecef - origin_ecef; }
  Eigen::Vector3d to_ecef(const Eigen::Vector3d& mesh_point) const { return mesh_point + origin_ecef; }
};

// Merges the tiles (each through its own CRS; points in overlaps are simply pooled, and points
// sharing a horizontal position become one vertex), subsamples, triangulates in a local ENU frame at
// the points' centre and returns the mesh. Heights are the tiles' heights in metres as stated: no
// geoid is applied (see LasGeodeticConverter). Throws skyreg::Error when no triangle remains.
SurfaceMesh build_surface_mesh(const std::vector<PointTile>& tiles, const geo::EarthModel& earth,
                               const SurfaceOptions& options = {});

// The indices of a uniform random subset of [0, n) of size min(k, n), ascending; the same for the
// same (n, k, seed) on every platform.
std::vector<size_t> random_subset(size_t n, size_t k, uint64_t seed);

}  // namespace skyreg::dataset
