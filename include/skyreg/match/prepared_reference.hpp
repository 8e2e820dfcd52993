#pragma once
// What the matching methods derive from a reference, made once and reused by every query against
// it: its keypoints (per detector and keypoint cap) and its surface mesh. At real reference sizes
// they are a large part of a query's time (a 1500 px tile: ~1.5 s of SIFT and ~0.9 s of mesh).
#include <map>
#include <memory>
#include <string>
#include <utility>

#include "skyreg/match/homography.hpp"
#include "skyreg/match/reference_surface.hpp"
#include "skyreg/recon/reference.hpp"

namespace skyreg::match {

// Lazy: each part is made on first use. Not thread-safe; keeps a reference to `ref`.
class PreparedReference {
 public:
  explicit PreparedReference(const recon::GeoReference& ref) : ref_(ref) {}
  PreparedReference(const recon::GeoReference&&) = delete;  // no temporaries, const or not

  const recon::GeoReference& reference() const { return ref_; }
  // Throws skyreg::Error as ReferenceSurface does.
  const ReferenceSurface& surface() const;
  // The reference image's features under `o`'s detector and keypoint cap.
  const Features& features(const MatchOptions& o) const;

 private:
  const recon::GeoReference& ref_;
  mutable std::unique_ptr<ReferenceSurface> surface_;
  mutable std::map<std::pair<std::string, int>, Features> features_;
};

}  // namespace skyreg::match
