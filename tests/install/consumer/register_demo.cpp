// Registers a synthetic drone view against its tile with skyreg's libraries: point maps from the
// oracle backbone, then pnp-dem on SIFT keypoints described by HardTFeat in the network plugin.
// Prints each method's median error against the exact ground truth and where the plugin was found.
#include <cstdio>
#include <string>

#include "skyreg/core/error.hpp"
#include "skyreg/eval/protocol.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/model/plugin_loader.hpp"
#include "skyreg/pipeline/register.hpp"
#include "skyreg/recon/reference.hpp"
#include "skyreg/synth/generator.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: register_demo WORK_DIR\n");
    return 2;
  }
  using namespace skyreg;
  try {
    synth::SynthOptions s;
    s.preset = "demo";
    s.views = 1;
    s.seed = 7;
    s.out = argv[1];
    s.progress = false;
    synth::run_synth(s);
    const std::string scene = std::string(argv[1]) + "/scene_000";
    const recon::GeoReference ref = recon::load_tile_reference(scene + "/reference/tile.tif",
                                                               scene + "/reference/dsm.tif", geo::EarthModel::sphere());
    const io::EvalNpz truth = io::read_eval_npz(scene + "/queries/query_000.npz");
    const cv::Mat query = io::read_image_bgr(scene + "/queries/query_000.png");

    model::use_torch_plugin();  // "mast3r", "torchscript" and the learned detectors
    pipeline::RegisterOptions o;
    for (const std::string method : {"pointmap", "pnp-dem"}) {
      o.method = method;
      o.match.detector = "sift-hardtfeat";  // HardTFeat runs in the plugin
      const pipeline::RegisterResult r = pipeline::register_query(query, ref, &truth.gps, o);
      if (!r.ok) {
        std::fprintf(stderr, "%s failed: %s\n", method.c_str(), r.failure.c_str());
        return 1;
      }
      std::printf("%s: median error %.2f m\n", method.c_str(), eval::evaluate_dense(truth.gps, r.latlon).median_m);
    }
    std::printf("plugin: %s\n", model::torch_plugin_location().c_str());
  } catch (const Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
  return 0;
}
