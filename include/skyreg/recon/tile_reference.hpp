#pragma once
// Orthographic references as users have them: an orthophoto in any CRS PROJ knows (geographic,
// projected, BoundCRS, compound), a DSM on any grid and CRS warped onto it by GDAL (or flat ground,
// or none), and tiles too large to load whole read as a window around a position prior.
#include <optional>
#include <string>

#include "skyreg/recon/reference.hpp"

namespace skyreg::recon {

// A circle on the ground around a position prior (WGS84 lat/lon).
struct GeoWindow {
  double lat_deg = 0, lon_deg = 0;
  double radius_m = 250;
};

struct TileOptions {
  std::string tile;  // GeoTIFF, COG, VRT or anything else GDAL opens
  std::string dsm;   // surface model on any grid and in any CRS; empty: none
  std::optional<double> ground_alt_m;  // without a DSM: flat ground at this height (metres)
  // Height unit of the DSM when it does not say (or says wrong): "m", "ft" or "ftUS". Empty: the
  // band's unit, else its vertical CRS's, else (projected in feet) its axes', else metres.
  std::string dsm_unit;
  std::optional<GeoWindow> window;  // read only the pixels around it
  // A tile or window whose long side is over this is read at a coarser resolution (averaged by GDAL,
  // from overviews where the file has them). 0: always at native resolution. Memory grows with the
  // reference's pixels (SIFT's pyramid of a 4000 px reference alone takes ~3 GB; pnp-dem peaks at
  // 2.1 GB on a 2048 px one): 1600 keeps a registration under 2 GB (bench/large_tile.sh).
  int max_side = 1600;
  // Whole tiles over this many pixels are refused (read a window instead): a whole read holds the
  // file's pixels before they are averaged down (7 GB for a 5000 px tile at native resolution).
  double max_whole_pixels = 36e6;
};

// Throws skyreg::Error with one clear message (naming the file) for a tile without a CRS or with one
// that cannot be placed on the Earth, a DSM that does not overlap it, a window off it, a tile too
// large to read whole.
GeoReference load_tile_reference(const TileOptions& o, const geo::EarthModel& earth);

// Parses "LAT,LON" or "LAT,LON,RADIUS_M" (degrees, metres); throws naming `option` otherwise.
GeoWindow parse_geo_window(const std::string& text, const std::string& option = "--prior");

}  // namespace skyreg::recon
