#pragma once
// Reciprocal nearest neighbours between two dense descriptor maps (MASt3R's local features), as the
// reference's fast_reciprocal_NNs finds them: query grid pixels every `subsample` pixels go to their
// nearest reference pixel and back to their nearest query pixel, until the pair maps onto itself
// (a mutual nearest neighbour) or `max_iterations` pass. Each nearest-neighbour search is coarse to
// fine: over every `coarse`-th pixel of the other map, then over the full-resolution window around
// the coarse winner. On a 512x384 pair of 24-dim descriptors (bench_recon) that takes 0.2-0.3 s on
// two cores against 5.5 s for the search over every pixel, and keeps 69% of its mutual pairs.
#include "skyreg/match/homography.hpp"
#include "skyreg/recon/pointmaps.hpp"

namespace skyreg::match {

struct ReciprocalOptions {
  int subsample = 8;       // query grid step, in descriptor-map pixels
  int coarse = 4;          // stride of the coarse search
  int max_iterations = 10;
  int border = 3;          // descriptor-map pixels ignored at the border (the reference ignores 3)
};

// Pairs in image pixels (DescriptorMap's grid-to-image mapping), `ratio` = 1 - cosine similarity
// (lower: more alike, as the ratio test's ordering); query_keypoints / ref_keypoints = grid pixels.
// Throws skyreg::Error when the maps are empty or of different descriptor sizes.
Matches reciprocal_matches(const recon::DescriptorMap& query, const recon::DescriptorMap& ref,
                           const ReciprocalOptions& o = {});

}  // namespace skyreg::match
