#include "skyreg/match/prepared_reference.hpp"

namespace skyreg::match {

const ReferenceSurface& PreparedReference::surface() const {
  if (!surface_) surface_ = std::make_unique<ReferenceSurface>(ref_);
  return *surface_;
}

const Features& PreparedReference::features(const MatchOptions& o) const {
  const auto key = std::make_pair(o.detector, o.max_features);
  auto it = features_.find(key);
  if (it == features_.end()) it = features_.emplace(key, detect_reference_features(ref_.bgr, o)).first;
  return it->second;
}

}  // namespace skyreg::match
