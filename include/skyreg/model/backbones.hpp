#pragma once
// The MASt3R network as a registration backbone (recon::Backbone): point maps, confidences and
// descriptors of a (query, reference) pair on the query's and the reference's pixel grids. Kept out of
// mast3r.hpp so that the network builds without the registration modules (scripts/gpu-check.sh).
#include <memory>

#include "skyreg/model/mast3r.hpp"
#include "skyreg/recon/pointmaps.hpp"

namespace skyreg::model {

// A recon::Backbone over a network held in memory (training validates with it): images resized to
// long side `size` (0: the checkpoint's train_long_side, else 512), reference as view 1.
std::unique_ptr<recon::Backbone> make_mast3r_backbone(std::shared_ptr<const Mast3rNet> net, int size = 0, int threads = 0);

}  // namespace skyreg::model
