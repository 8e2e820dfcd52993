// skyreg build: a benchmark from LiDAR (LAS) and orthophoto tiles (GeoTIFF), in synth's layout.
#include <cstdio>
#include <memory>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/dataset/builder.hpp"
#include "skyreg/eval/dataset_eval.hpp"

namespace skyreg::app {

namespace {
struct BuildCli {
  dataset::BuildOptions o;
  std::string size = "512x384", shard = "0/1", earth = "sphere", protocol, crop;
  bool quiet = false, uncompressed = false;
};

int run_build_cli(BuildCli c) {
  parse_size(c.size, c.o.width, c.o.height);
  eval::parse_shard(c.shard, c.o.shard_index, c.o.shard_count);
  c.o.earth = geo::EarthModel::parse(c.earth);
  if (!c.protocol.empty() && !c.o.cameras.empty()) fail("give --cameras or --protocol, not both");
  if (!c.protocol.empty()) c.o.protocol = c.protocol;
  if (!c.crop.empty()) {
    dataset::GeoBox b;
    char extra = 0;
    if (std::sscanf(c.crop.c_str(), "%lf,%lf,%lf,%lf%c", &b.lat_min, &b.lon_min, &b.lat_max, &b.lon_max, &extra) != 4)
      fail("--crop must look like LAT_MIN,LON_MIN,LAT_MAX,LON_MAX, got '" + c.crop + "'");
    c.o.crop = b;
  }
  c.o.progress = !c.quiet;
  c.o.compress = !c.uncompressed;
  const dataset::BuildSummary s = dataset::run_build(c.o);
  for (const auto& n : s.notes) std::fprintf(stderr, "build: note: %s\n", n.c_str());
  for (const auto& k : s.skips)
    std::printf("skipped %s%s%s: %s\n", k.tile.c_str(), k.tile.empty() || k.query.empty() ? "" : " ", k.query.c_str(),
                k.reason.c_str());
  const std::string rebuilt = s.tiles_rebuilt ? ", " + std::to_string(s.tiles_rebuilt) + " rebuilt: their inputs changed" : "";
  std::printf("build: %zu tile(s) in this shard (%zu already complete%s), "
              "%zu queries built, %zu existing kept, %zu skipped; %.1f s (surfaces %.1f s), %.2f M rays -> "
              "%s/manifest.json\n",
              s.tiles, s.tiles_complete, rebuilt.c_str(), s.queries_built, s.queries_existing, s.skips.size(), s.seconds,
              s.surface_seconds, double(s.rays) / 1e6, c.o.out.c_str());
  // A shard may hold no usable tile while the others do; a whole run that built nothing is an error.
  if (c.o.shard_count == 1 && s.queries_built + s.queries_existing == 0)
    fail("nothing was built: every tile or camera was skipped (the reasons are above)");
  return 0;
}
}  // namespace

void add_build_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<BuildCli>();
  CLI::App* s = app.add_subcommand("build", "Benchmark from LiDAR (LAS) and reference tiles (GeoTIFF): depth and per-pixel GPS by ray casting");
  s->add_option("--las", c->o.las, "LAS files or folders (LiDAR; neighbours of a tile are merged)")->required();
  s->add_option("--tiles", c->o.tiles, "reference GeoTIFF files or folders")->required();
  s->add_option("--cameras", c->o.cameras, "camera file (CSV or JSON; see docs/build.md)");
  s->add_option("--protocol", c->protocol, "urban: 100 m above a ground point, 45 deg pitch, random yaw (the default)");
  s->add_option("--points", c->o.points, "CSV of lat,lon ground points for the protocol (default: uniform over each tile)");
  s->add_option("--per-tile", c->o.per_tile, "protocol queries per tile")->capture_default_str();
  s->add_option("--images", c->o.images, "folder of drone images named like the cameras");
  s->add_option("--out", c->o.out, "output folder")->required();
  s->add_option("--seed", c->o.seed, "random seed (same seed, same bytes)")->capture_default_str();
  s->add_option("--size", c->size, "query size WIDTHxHEIGHT (protocol, and cameras without one)")->capture_default_str();
  s->add_option("--shard", c->shard, "tiles i, i+n, ... of the sorted tile list (0-based i/n)")->capture_default_str();
  s->add_option("--max-points", c->o.max_points, "LiDAR points per tile surface, 0 = all")->capture_default_str();
  s->add_option("--max-edge", c->o.max_edge_m, "drop mesh triangles with a longer horizontal edge (m)")->capture_default_str();
  s->add_option("--margin", c->o.margin_m, "LiDAR used beyond each tile edge (m)")->capture_default_str();
  s->add_option("--gsd", c->o.gsd_m, "reference pixel size in metres (default: the tile's own)");
  s->add_option("--crop", c->crop, "only LAT_MIN,LON_MIN,LAT_MAX,LON_MAX of the tiles");
  s->add_option("--las-crs", c->o.las_crs,
                "CRS of the LAS files that state none, with a vertical part for their heights' unit (e.g. EPSG:2263+6360)");
  s->add_flag("--las-crs-force", c->o.las_crs_force, "--las-crs for every LAS file, over the CRS it states (a wrong one)");
  s->add_option("--las-z-unit", c->o.las_z_unit,
                "height unit of the LAS files that state no vertical unit: m, ft or ftUS (default: their horizontal unit)");
  s->add_option("--earth", c->earth, "earth model for ECEF and lat/lon: sphere (SkyReg) or wgs84")->capture_default_str();
  s->add_option("--threads", c->o.threads, "threads (default: all cores)");
  s->add_flag("--uncompressed", c->uncompressed, "store query NPZ files without deflate (larger, much faster to write)");
  s->add_flag("-q,--quiet", c->quiet, "no progress bar");
  s->callback([c, &run] { run = [c] { return run_build_cli(*c); }; });
}

}  // namespace skyreg::app
