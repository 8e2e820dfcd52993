// skyreg synth: synthetic drone/satellite benchmarks with exact ground truth.
#include <cstdio>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/synth/generator.hpp"

namespace skyreg::app {

namespace {
struct SynthCli {
  synth::SynthOptions o;
  std::string size = "512x384", sat_size, earth = "sphere", sat_sensor = "ideal", epoch_gap = "none";
  bool no_shadows = false, static_world = false, quiet = false;
};

int run_synth_cli(SynthCli c) {
  parse_size(c.size, c.o.width, c.o.height);
  if (!c.sat_size.empty()) {
    parse_size(c.sat_size, c.o.sat_width, c.o.sat_height, "--sat-size");
    if (c.o.sat_width == 0 && c.o.sat_height == 0)  // 0x0 would read as "not given" below
      fail("--sat-size must be between 16x16 and 8192x8192, got " + c.sat_size);
  }
  c.o.earth = geo::EarthModel::parse(c.earth);
  c.o.satellite_sensor = synth::satellite_sensor_by_name(c.sat_sensor);
  c.o.epoch_gap = synth::epoch_gap_by_name(c.epoch_gap);
  c.o.shadows = !c.no_shadows;
  c.o.vehicles_move = !c.static_world;
  c.o.progress = !c.quiet;
  const synth::SynthSummary s = synth::run_synth(c.o);
  std::printf("synth %s: %d scene(s), %d view(s) in %.1f s, %.2f M rays (%.2f M rays/s) -> %s/manifest.json\n",
              c.o.preset.c_str(), s.scenes, s.views, s.seconds, double(s.rays) / 1e6,
              double(s.rays) / 1e6 / std::max(1e-9, s.seconds), c.o.out.c_str());
  return 0;
}
}  // namespace

void add_synth_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<SynthCli>();
  CLI::App* s = app.add_subcommand("synth", "Synthetic drone/satellite scenes with exact per-pixel ground truth");
  s->add_option("--preset", c->o.preset, "urban, suburban, flat or demo")->capture_default_str();
  s->add_option("--scenes", c->o.scenes, "number of scenes")->capture_default_str();
  s->add_option("--views", c->o.views, "drone views per scene")->capture_default_str();
  s->add_option("--seed", c->o.seed, "random seed (same seed, same bytes)")->capture_default_str();
  s->add_option("--size", c->size, "drone view size WIDTHxHEIGHT")->capture_default_str();
  s->add_option("--sat-size", c->sat_size,
                 "suburban: satellite view size WIDTHxHEIGHT (default: --size; same pose and vertical FOV)");
  s->add_option("--sat-sensor", c->sat_sensor,
                 "how the reference is recorded: ideal (the rendering) or web (a web-map tile: blurred, "
                 "mosaicked, colour-processed, noisy, JPEG)")
      ->capture_default_str();
  s->add_option("--epoch-gap", c->epoch_gap,
                "when the reference was captured: none (the drone's day), season (another season: leaf-off trees, "
                "dry grass, low sun) or years (years before: also re-covered roofs, worn markings, other cars, "
                "another sensor's colours)")
      ->capture_default_str();
  s->add_option("--tile-px", c->o.tile_px, "reference tile size in pixels (default: about 1 m per pixel)");
  s->add_option("--tile-crs", c->o.tile_crs,
                "grid of tile.tif and dsm.tif: utm (the scene's zone) or any CRS PROJ knows (EPSG:n, WKT, PROJ "
                "string; default: lat/lon, EPSG:4326)");
  s->add_option("--spp", c->o.spp_side, "antialiasing: N x N samples per pixel")->capture_default_str();
  s->add_option("--earth", c->earth, "earth model for lat/lon: sphere (SkyReg) or wgs84")->capture_default_str();
  s->add_option("--threads", c->o.threads, "render threads (default: all cores)");
  s->add_option("--out", c->o.out, "output folder")->required();
  s->add_flag("--no-shadows", c->no_shadows, "no shadow rays (faster)");
  s->add_flag("--static-world", c->static_world,
              "the reference and the drone views show the same vehicles (default: two captures, traffic moved)");
  s->add_flag("-q,--quiet", c->quiet, "no progress bar");
  s->callback([c, &run] { run = [c] { return run_synth_cli(*c); }; });
}

}  // namespace skyreg::app
