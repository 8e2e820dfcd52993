#pragma once
// Polygons made valid by GEOS (through GDAL's OGR): an outline that crosses itself (the ground
// outline of an oblique photo folds where relief hides the ground) becomes the area it encloses,
// which GIS tools can intersect, buffer and measure.
#include <array>
#include <vector>

namespace skyreg::io {

using Ring = std::vector<std::array<double, 2>>;  // (x, y) = (lon, lat), open (first point not repeated)
struct Polygon {
  Ring exterior;
  std::vector<Ring> holes;
};

// The polygons as given when they are valid (the exteriors as one multipolygon); otherwise GEOS's
// make-valid of them ("structure" method: the area inside the rings). Exteriors come out
// counter-clockwise and holes clockwise (RFC 7946), open. Throws skyreg::Error when GDAL cannot be
// loaded.
std::vector<Polygon> valid_polygons(const std::vector<Ring>& exteriors);

}  // namespace skyreg::io
