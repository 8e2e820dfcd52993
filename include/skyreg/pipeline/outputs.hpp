#pragma once
// The files `skyreg register` writes for one query: latlon.npz, latlon.tif, summary.json, overlay.png,
// mosaic.tif, footprint.geojson. They are written into a staging folder inside the output folder and
// moved into place together at the end, so a run that fails or is killed leaves the previous run's
// files as they were, never a mix of two runs.
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/pipeline/register.hpp"
#include "skyreg/recon/reference.hpp"

namespace skyreg::pipeline {

// Creates the output folder (with its parents) and checks that files can be made in it, with the
// reason when not: called before a registration, so that a bad --out is said before the work.
void prepare_output_folder(const std::string& dir);

// Removes every file write_outputs writes from `dir` (a folder run's photo that now fails before its
// own are written: they describe another file).
void remove_outputs(const std::string& dir);

// Writes every output into `dir`. The summary is written even for a failed run; the maps of an earlier
// run into the folder are then removed, so that nothing in it describes another run.
void write_outputs(const RegisterResult& r, const cv::Mat& query_bgr, const recon::GeoReference& ref,
                   const std::string& dir);

// The query drawn on a width x height grid, given each query pixel's fractional grid position (centre
// convention, row-major like the query; NaN where unknown). Each 2x2 block of registered pixels is two
// triangles whose colour is sampled back from the photo, so a continuous surface leaves no holes. A
// block that spans over 3x its neighbours' (and over 2 grid pixels) is an occlusion edge and is not
// drawn, nor one over 50x the image's median span (a photo pixel smeared across the grid). Where drawn
// triangles overlap, the larger `rank` wins (per query pixel, interpolated; NaN or an empty vector:
// below any known rank, the later drawn wins): the height for a map seen from above, minus the
// distance to the camera for a perspective view.
struct GridImage {
  cv::Mat bgr;      // CV_8UC3, black where not covered
  cv::Mat covered;  // CV_8U, 255 where the photo was drawn
};
GridImage warp_onto_grid(const cv::Mat& query_bgr, const io::LatLonMap& m, const std::vector<double>& grid_x,
                         const std::vector<double>& grid_y, const std::vector<double>& rank, int width,
                         int height);

// Each query pixel's place on the reference's pixels (NaN where not registered or, for a perspective
// reference, behind its camera) and its rank there: the height on a map seen from above, minus the
// distance to the camera for a perspective view, so that a facade's foot hides behind its roof.
struct ReferencePlacement {
  std::vector<double> x, y, rank;
};
ReferencePlacement place_on_reference(const recon::GeoReference& ref, const io::LatLonMap& m);

// The outline of the registered pixels as a GeoJSON FeatureCollection (RFC 7946: lon/lat, exterior
// rings counter-clockwise, 7 decimals), simplified on the ground and made valid: one Polygon, or a
// MultiPolygon for separate registered regions (specks under 1% of the largest are left out); a
// Point when every registered pixel is one place; a null geometry when nothing is registered.
std::string footprint_geojson(const io::LatLonMap& m, const nlohmann::json& properties);

}  // namespace skyreg::pipeline
