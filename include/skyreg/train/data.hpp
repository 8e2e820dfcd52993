#pragma once
// Training pairs for the network (torch-free): (query, reference) pairs from `skyreg synth` /
// `skyreg build` folders (manifest.json) and SkyReg scene folders, their ground-truth point maps in
// the reference frame (Eq. 7 of the paper: depth + camera, or the per-pixel lat/lon/alt, to ECEF,
// then into recon::reference_frame), and augmented samples at the network's resolution.
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json_fwd.hpp>
#include <opencv2/core.hpp>

#include "skyreg/geo/earth_model.hpp"
#include "skyreg/recon/reference.hpp"

namespace skyreg::train {

struct PairFiles {
  std::string query_image, query_npz;  // eval NPZ (lat/lon/alt) or frame NPZ (depth + camera)
  std::string reference;               // tile.tif (with dsm.tif beside it) or a perspective image
  std::string reference_npz;           // the perspective reference's frame NPZ; empty for tiles
  std::string source;                  // the data folder it came from
};

// manifest.json pairs of `split` ("all" or the preset's name: every pair), or, without a manifest,
// the SkyReg scene folders below `dir` (each query with the reference of the same file stem, else
// the scene's first reference). Throws skyreg::Error when `dir` has neither.
std::vector<PairFiles> list_pairs(const std::string& dir, const std::string& split);
// The pairs of a parsed manifest.json (paths relative to `dir`); malformed ones throw skyreg::Error
// naming `where`.
std::vector<PairFiles> pairs_from_manifest(const nlohmann::json& manifest, const std::string& dir,
                                           const std::string& split, const std::string& where);

// The pair's reference: the tile with the dsm.tif beside it, or the perspective view and its frame NPZ.
recon::GeoReference load_reference(const PairFiles& f, const geo::EarthModel& earth);

// One pair with its ground truth at a working resolution (long side at most `max_side`; images by
// area averaging, points by the nearest full-resolution pixel so depth edges stay sharp).
struct LoadedPair {
  cv::Mat query_bgr, ref_bgr;                     // CV_8UC3
  std::vector<Eigen::Vector3f> query_pts, ref_pts;  // row-major, reference frame, NaN = no point
  bool tile = false;
  std::string name;  // the query file, for messages
};
// The reference is shared between the pairs that use it (a tile serves every query of its scene).
class PairLoader {
 public:
  PairLoader(geo::EarthModel earth, int max_side);
  ~PairLoader();
  // Throws skyreg::Error naming the file that cannot be read.
  LoadedPair load(const PairFiles& f);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct SampleOptions {
  int long_side = 128;      // both views: long side, short side by aspect, multiples of 16
  double crop_min = 0.85;   // each view keeps a random crop of at least this fraction per side
  double jitter = 0.2;      // colour jitter strength (brightness, contrast, saturation), 0 = off
};

// A sample as the network takes it: channels-first RGB in [-1,1], points channels-last.
struct Sample {
  int qw = 0, qh = 0, rw = 0, rh = 0;
  std::vector<float> query_rgb, ref_rgb;    // 3*h*w
  std::vector<float> query_pts, ref_pts;    // h*w*3, 0 where invalid
  std::vector<uint8_t> query_valid, ref_valid;
};
// The network size of an image of w x h at `long_side` (multiples of 16, like prepare_image's crop).
void network_size(int w, int h, int long_side, int& nw, int& nh);
// Deterministic in `seed`. Crops change only which pixels are seen: the points stay in the
// reference camera's frame, so geometry stays consistent (a crop is a change of intrinsics).
Sample make_sample(const LoadedPair& p, const SampleOptions& o, uint64_t seed);

}  // namespace skyreg::train
