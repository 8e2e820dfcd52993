// Training pairs: listing, ground-truth point maps in the reference frame, augmented samples.
#include "skyreg/train/data.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <mutex>
#include <random>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "skyreg/core/error.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/io/skyreg_folder.hpp"
#include "skyreg/io/skyreg_formats.hpp"
#include "skyreg/recon/pointmaps.hpp"
#include "skyreg/recon/reference.hpp"

namespace fs = std::filesystem;

namespace skyreg::train {

std::vector<PairFiles> pairs_from_manifest(const nlohmann::json& manifest, const std::string& dir,
                                           const std::string& split, const std::string& where) {
  std::vector<PairFiles> out;
  const fs::path root(dir);
  try {
    if (!manifest.is_object() || !manifest.contains("pairs") || !manifest["pairs"].is_array())
      fail(where, "a manifest needs a 'pairs' array");
    const auto preset = manifest.find("preset");
    const bool whole = split == "all" || (preset != manifest.end() && preset->is_string() && *preset == split);
    for (const auto& p : manifest["pairs"]) {
      if (!p.is_object()) fail(where, "every entry of 'pairs' must be an object");
      const auto sp = p.find("split");
      if (!whole && (sp == p.end() || !sp->is_string() || *sp != split)) continue;
      PairFiles f;
      f.query_npz = (root / p.at("query").get<std::string>()).string();
      f.query_image = (root / p.at("query_image").get<std::string>()).string();
      const fs::path r = root / p.at("reference").get<std::string>();
      if (r.extension() == ".npz") {  // a perspective satellite view: GT_Sat_NPZ + GT_Sat_Images
        f.reference_npz = r.string();
        f.reference = (r.parent_path().parent_path() / "GT_Sat_Images" / (r.stem().string() + ".png")).string();
      } else {
        f.reference = r.string();
      }
      f.source = dir;
      out.push_back(f);
    }
  } catch (const nlohmann::json::exception& e) {  // a missing key or a wrong type
    fail(where, std::string("malformed manifest: ") + e.what());
  }
  return out;
}

std::vector<PairFiles> list_pairs(const std::string& dir, const std::string& split) {
  const fs::path root(dir);
  if (fs::exists(root / "manifest.json"))
    return pairs_from_manifest(io::read_json((root / "manifest.json").string()), dir, split,
                               (root / "manifest.json").string());
  std::vector<PairFiles> out;
  if (!fs::is_directory(root)) fail(dir, "no such data folder");
  for (const io::SkyRegScene& s : io::scan_skyreg_dataset(dir)) {
    if (s.references.empty()) continue;
    for (const io::SkyRegView& q : s.queries) {
      if (q.image_path.empty()) continue;
      const io::SkyRegView* ref = &s.references.front();
      for (const auto& r : s.references)
        if (r.name == q.name) ref = &r;
      if (ref->image_path.empty()) continue;
      out.push_back({q.image_path, q.npz_path, ref->image_path, ref->npz_path, dir});
    }
  }
  if (out.empty()) fail(dir, "neither a manifest.json nor SkyReg scene folders (GT_Images + GT_NPZ + GT_Sat_*) with pairs");
  return out;
}

recon::GeoReference load_reference(const PairFiles& f, const geo::EarthModel& earth) {
  if (!f.reference_npz.empty()) return recon::load_frame_reference(f.reference, f.reference_npz, earth);
  return recon::load_tile_reference(f.reference, (fs::path(f.reference).parent_path() / "dsm.tif").string(), earth);
}

namespace {

// Working size: the long side at most max_side, the aspect kept.
cv::Size working_size(int w, int h, int max_side) {
  const double s = std::min(1.0, double(max_side) / std::max(w, h));
  return {std::max(1, int(std::lround(w * s))), std::max(1, int(std::lround(h * s)))};
}

// Points at the working size: each working pixel takes the full-resolution pixel under its centre
// (averaging across a depth edge would invent points on neither surface).
std::vector<Eigen::Vector3f> resample_points(const std::vector<Eigen::Vector3f>& pts, int w, int h, cv::Size to) {
  std::vector<Eigen::Vector3f> out(size_t(to.width) * to.height);
  for (int y = 0; y < to.height; ++y) {
    const int sy = std::min(h - 1, int((y + 0.5) * h / to.height));
    for (int x = 0; x < to.width; ++x) {
      const int sx = std::min(w - 1, int((x + 0.5) * w / to.width));
      out[size_t(y) * to.width + x] = pts[size_t(sy) * w + sx];
    }
  }
  return out;
}

cv::Mat resize_area(const cv::Mat& m, cv::Size to) {
  if (m.size() == to) return m.clone();
  cv::Mat r;
  cv::resize(m, r, to, 0, 0, cv::INTER_AREA);
  return r;
}

}  // namespace

struct PairLoader::Impl {
  geo::EarthModel earth;
  int max_side;
  struct Ref {
    cv::Mat bgr;
    std::vector<Eigen::Vector3f> pts;
    recon::ReferenceFrame frame;
    bool tile;
  };
  std::map<std::string, std::shared_ptr<Ref>> refs;
  std::mutex mutex;

  std::shared_ptr<Ref> reference(const PairFiles& f) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      const auto it = refs.find(f.reference);
      if (it != refs.end()) return it->second;
    }
    const recon::GeoReference g = load_reference(f, earth);
    auto r = std::make_shared<Ref>();
    r->frame = recon::reference_frame(g);
    r->tile = !g.camera.has_value();
    const Eigen::Vector3f nan3 = Eigen::Vector3f::Constant(std::nanf(""));
    std::vector<Eigen::Vector3f> pts(g.ecef.size(), nan3);
    for (size_t i = 0; i < pts.size(); ++i)
      if (g.valid.data[i]) pts[i] = r->frame.to_frame(g.ecef.data[i]);
    const cv::Size ws = working_size(g.width(), g.height(), max_side);
    r->bgr = resize_area(g.bgr, ws);
    r->pts = resample_points(pts, g.width(), g.height(), ws);
    std::lock_guard<std::mutex> lock(mutex);
    return refs.emplace(f.reference, r).first->second;
  }
};

PairLoader::PairLoader(geo::EarthModel earth, int max_side) : impl_(new Impl{earth, max_side, {}, {}}) {}
PairLoader::~PairLoader() = default;

LoadedPair PairLoader::load(const PairFiles& f) {
  const auto ref = impl_->reference(f);
  const cv::Mat q = io::read_image_bgr(f.query_image);
  const io::LatLonMap gt = io::read_ground_truth_npz(f.query_npz, impl_->earth, true);
  if (gt.cols() != q.cols || gt.rows() != q.rows)
    fail(f.query_npz, "ground truth is " + std::to_string(gt.cols()) + "x" + std::to_string(gt.rows()) +
                          " but the image " + f.query_image + " is " + std::to_string(q.cols) + "x" +
                          std::to_string(q.rows));
  if (gt.alt.empty()) fail(f.query_npz, "ground truth has no altitude, so no 3D points");
  const Eigen::Vector3f nan3 = Eigen::Vector3f::Constant(std::nanf(""));
  std::vector<Eigen::Vector3f> pts(gt.lat.size(), nan3);
  for (size_t i = 0; i < pts.size(); ++i)
    if (gt.valid.data[i] && std::isfinite(gt.alt.data[i]))
      pts[i] = ref->frame.to_frame(impl_->earth.to_ecef({gt.lat.data[i], gt.lon.data[i], gt.alt.data[i]}));
  LoadedPair p;
  const cv::Size ws = working_size(q.cols, q.rows, impl_->max_side);
  p.query_bgr = resize_area(q, ws);
  p.query_pts = resample_points(pts, q.cols, q.rows, ws);
  p.ref_bgr = ref->bgr;
  p.ref_pts = ref->pts;
  p.tile = ref->tile;
  p.name = f.query_npz;
  return p;
}

void network_size(int w, int h, int long_side, int& nw, int& nh) {
  const double s = double(long_side) / std::max(w, h);
  nw = std::max(16, int(std::lround(w * s)) / 16 * 16);
  nh = std::max(16, int(std::lround(h * s)) / 16 * 16);
}

namespace {

struct View {
  std::vector<float> rgb, pts;
  std::vector<uint8_t> valid;
  int w = 0, h = 0;
};

// A random crop (at least crop_min of each side, same fraction for both so the aspect stays), scaled
// to the network size; colour jitter on the result. Points come from the working pixel under each
// network pixel's centre.
View make_view(const cv::Mat& bgr, const std::vector<Eigen::Vector3f>& pts, const SampleOptions& o, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const double keep = o.crop_min >= 1 ? 1.0 : o.crop_min + (1 - o.crop_min) * u01(rng);
  const double cw = bgr.cols * keep, ch = bgr.rows * keep;
  const double x0 = (bgr.cols - cw) * u01(rng), y0 = (bgr.rows - ch) * u01(rng);
  View v;
  network_size(bgr.cols, bgr.rows, o.long_side, v.w, v.h);
  // Affine map network pixel centre -> working pixel coordinates (centre convention).
  const double sx = cw / v.w, sy = ch / v.h;
  cv::Mat M = (cv::Mat_<double>(2, 3) << sx, 0, x0 + 0.5 * sx - 0.5, 0, sy, y0 + 0.5 * sy - 0.5);
  cv::Mat src = bgr;
  if (sx > 1.5 || sy > 1.5) {  // prefilter a strong downscale (warpAffine samples, it does not average)
    cv::resize(bgr, src, cv::Size(), 1 / std::max(1.0, sx), 1 / std::max(1.0, sy), cv::INTER_AREA);
    const double fx = double(src.cols) / bgr.cols, fy = double(src.rows) / bgr.rows;
    M = (cv::Mat_<double>(2, 3) << sx * fx, 0, (x0 + 0.5 * sx) * fx - 0.5, 0, sy * fy, (y0 + 0.5 * sy) * fy - 0.5);
  }
  cv::Mat warped;
  cv::warpAffine(src, warped, M, cv::Size(v.w, v.h), cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REFLECT);
  // Colour jitter in RGB [0,1]: brightness, contrast, saturation.
  const double b = o.jitter * (2 * u01(rng) - 1), c = 1 + o.jitter * (2 * u01(rng) - 1),
               s = 1 + o.jitter * (2 * u01(rng) - 1);
  const size_t n = size_t(v.w) * v.h;
  v.rgb.resize(3 * n);
  const cv::Scalar m = cv::mean(warped);
  const double mean = (m[0] + m[1] + m[2]) / (3 * 255.0);
  for (size_t i = 0; i < n; ++i) {
    const cv::Vec3b px = warped.at<cv::Vec3b>(int(i / v.w), int(i % v.w));
    const double rgb[3] = {px[2] / 255.0, px[1] / 255.0, px[0] / 255.0};
    const double grey = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2];
    for (int k = 0; k < 3; ++k) {
      double x = grey + s * (rgb[k] - grey);  // saturation
      x = mean + c * (x - mean) + b;          // contrast about the mean, brightness
      v.rgb[k * n + i] = float(std::clamp(x, 0.0, 1.0) * 2 - 1);
    }
  }
  v.pts.assign(3 * n, 0.0f);
  v.valid.assign(n, 0);
  for (int y = 0; y < v.h; ++y)
    for (int x = 0; x < v.w; ++x) {
      const int wx = std::clamp(int(x0 + (x + 0.5) * sx), 0, bgr.cols - 1);
      const int wy = std::clamp(int(y0 + (y + 0.5) * sy), 0, bgr.rows - 1);
      const Eigen::Vector3f& p = pts[size_t(wy) * bgr.cols + wx];
      if (!p.allFinite()) continue;
      const size_t i = size_t(y) * v.w + x;
      v.valid[i] = 1;
      for (int k = 0; k < 3; ++k) v.pts[3 * i + k] = p[k];
    }
  return v;
}

}  // namespace

Sample make_sample(const LoadedPair& p, const SampleOptions& o, uint64_t seed) {
  std::mt19937_64 rng(seed);
  View q = make_view(p.query_bgr, p.query_pts, o, rng);
  View r = make_view(p.ref_bgr, p.ref_pts, o, rng);
  Sample s;
  s.qw = q.w, s.qh = q.h, s.rw = r.w, s.rh = r.h;
  s.query_rgb = std::move(q.rgb), s.query_pts = std::move(q.pts), s.query_valid = std::move(q.valid);
  s.ref_rgb = std::move(r.rgb), s.ref_pts = std::move(r.pts), s.ref_valid = std::move(r.valid);
  return s;
}

}  // namespace skyreg::train
