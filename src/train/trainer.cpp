// The training loop of `skyreg train`.
#include "skyreg/train/trainer.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <mutex>
#include <random>
#include <sstream>
#include <thread>
#include <unistd.h>

#include <ATen/autocast_mode.h>
#include <nlohmann/json.hpp>

#include "distributed.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/core/fs.hpp"
#include "skyreg/core/progress.hpp"
#include "skyreg/eval/protocol.hpp"
#include "skyreg/io/image.hpp"
#include "skyreg/io/json.hpp"
#include "skyreg/model/backbones.hpp"
#include "skyreg/model/runner.hpp"
#include "skyreg/pipeline/register.hpp"
#include "skyreg/recon/reference.hpp"
#include "skyreg/train/data.hpp"

namespace fs = std::filesystem;
using torch::Tensor;

namespace skyreg::train {

namespace {

uint64_t mix(uint64_t a, uint64_t b) {  // splitmix64 of a combined key: seeds for (seed, epoch, sample)
  uint64_t z = a * 0x9E3779B97F4A7C15ULL + b + 0x632BE59BD9B4E5ULL;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// Which pair each sample number of an epoch uses: every source gets its weight's share of the
// epoch (cycling through its own pairs in a fresh order when it has fewer), all shuffled together.
class EpochPlan {
 public:
  EpochPlan(std::vector<std::vector<size_t>> by_source, std::vector<double> weights, int64_t epoch_len, uint64_t seed)
      : by_source_(std::move(by_source)), weights_(std::move(weights)), len_(epoch_len), seed_(seed) {}
  int64_t length() const { return len_; }
  size_t pair_of(int64_t sample) {
    const int64_t epoch = sample / len_;
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = plans_.find(epoch);
    if (it == plans_.end()) {
      if (plans_.size() > 4) plans_.erase(plans_.begin());
      it = plans_.emplace(epoch, make(epoch)).first;
    }
    return it->second[size_t(sample % len_)];
  }

 private:
  std::vector<size_t> make(int64_t epoch) const {
    std::mt19937_64 rng(mix(seed_, uint64_t(epoch)));
    double total = 0;
    for (double w : weights_) total += w;
    std::vector<size_t> plan;
    int64_t given = 0;
    for (size_t s = 0; s < by_source_.size(); ++s) {
      const int64_t n = s + 1 == by_source_.size() ? len_ - given : int64_t(std::llround(len_ * weights_[s] / total));
      given += n;
      std::vector<size_t> order;
      for (int64_t k = 0; k < n; ++k) {
        if (order.empty()) {
          order = by_source_[s];
          std::shuffle(order.begin(), order.end(), rng);
        }
        plan.push_back(order.back());
        order.pop_back();
      }
    }
    std::shuffle(plan.begin(), plan.end(), rng);
    return plan;
  }
  std::vector<std::vector<size_t>> by_source_;
  std::vector<double> weights_;
  int64_t len_;
  uint64_t seed_;
  std::mutex mutex_;
  std::map<int64_t, std::vector<size_t>> plans_;
};

struct Batch {  // one micro-batch of this process
  Tensor query, ref, query_pts, ref_pts, query_valid, ref_valid;
};

Batch collate(const std::vector<Sample>& s) {
  const int64_t B = int64_t(s.size());
  const auto f = torch::kFloat32;
  Batch b;
  b.query = torch::empty({B, 3, s[0].qh, s[0].qw}, f);
  b.ref = torch::empty({B, 3, s[0].rh, s[0].rw}, f);
  b.query_pts = torch::empty({B, s[0].qh, s[0].qw, 3}, f);
  b.ref_pts = torch::empty({B, s[0].rh, s[0].rw, 3}, f);
  b.query_valid = torch::empty({B, s[0].qh, s[0].qw}, torch::kBool);
  b.ref_valid = torch::empty({B, s[0].rh, s[0].rw}, torch::kBool);
  for (int64_t i = 0; i < B; ++i) {
    if (s[i].qw != s[0].qw || s[i].qh != s[0].qh || s[i].rw != s[0].rw || s[i].rh != s[0].rh)
      fail("training pairs of different image shapes in one batch (use data of one aspect per run, or --batch 1)");
    auto copy = [](Tensor dst, const auto& v) { std::memcpy(dst.data_ptr(), v.data(), v.size() * sizeof(v[0])); };
    copy(b.query[i], s[i].query_rgb);
    copy(b.ref[i], s[i].ref_rgb);
    copy(b.query_pts[i], s[i].query_pts);
    copy(b.ref_pts[i], s[i].ref_pts);
    copy(b.query_valid[i], s[i].query_valid);
    copy(b.ref_valid[i], s[i].ref_valid);
  }
  return b;
}

// Makes the micro-batches of upcoming steps on worker threads, in order. What a batch holds is a
// function of (seed, sample number) only, so a resumed run sees exactly the batches it would have.
class BatchQueue {
 public:
  using MakeFn = std::function<Batch(int64_t micro)>;
  BatchQueue(MakeFn make, int64_t first, int64_t end, int workers)
      : make_(std::move(make)), next_(first), end_(end), taken_(first) {
    for (int w = 0; w < std::max(1, workers); ++w) threads_.emplace_back([this] { work(); });
  }
  ~BatchQueue() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    cv_.notify_all();
    for (auto& t : threads_) t.join();
  }
  Batch take(int64_t micro) {
    std::unique_lock<std::mutex> lock(mutex_);
    cv_.wait(lock, [&] { return ready_.count(micro) || errors_.count(micro); });
    if (errors_.count(micro)) fail(errors_.at(micro));
    Batch b = std::move(ready_.at(micro));
    ready_.erase(micro);
    taken_ = micro + 1;
    cv_.notify_all();
    return b;
  }

 private:
  void work() {
    for (;;) {
      int64_t m;
      {
        std::unique_lock<std::mutex> lock(mutex_);
        cv_.wait(lock, [&] { return stop_ || (next_ < end_ && next_ < taken_ + kAhead); });
        if (stop_) return;
        m = next_++;
      }
      try {
        Batch b = make_(m);
        std::lock_guard<std::mutex> lock(mutex_);
        ready_.emplace(m, std::move(b));
      } catch (const std::exception& e) {
        std::lock_guard<std::mutex> lock(mutex_);
        errors_.emplace(m, e.what());
      }
      cv_.notify_all();
    }
  }
  static constexpr int64_t kAhead = 3;
  MakeFn make_;
  int64_t next_, end_, taken_;
  bool stop_ = false;
  std::map<int64_t, Batch> ready_;
  std::map<int64_t, std::string> errors_;
  std::mutex mutex_;
  std::condition_variable cv_;
  std::vector<std::thread> threads_;
};

bool frozen(const std::string& name, const std::vector<std::string>& freeze) {
  for (const std::string& f : freeze) {
    std::vector<std::string> prefixes;
    if (f == "encoder") prefixes = {"patch_embed.", "enc_blocks.", "enc_norm.", "mask_token"};
    else if (f == "decoder") prefixes = {"decoder_embed.", "dec_blocks.", "dec_blocks2.", "dec_norm."};
    else if (f == "heads") prefixes = {"downstream_head1.", "downstream_head2."};
    else prefixes = {f};
    for (const std::string& p : prefixes)
      if (name.rfind(p, 0) == 0) return true;
  }
  return false;
}

// ---- checkpoints: <out>/checkpoints/step_NNNNNNNN/{model.safetensors, optimizer.pt, state.json},
// each written into a temporary folder that is renamed when complete.
std::string step_name(int64_t step) {
  char b[32];
  std::snprintf(b, sizeof b, "step_%08lld", static_cast<long long>(step));
  return b;
}

std::optional<fs::path> newest_checkpoint(const fs::path& out) {
  const fs::path dir = out / "checkpoints";
  if (!fs::is_directory(dir)) return std::nullopt;
  std::optional<fs::path> best;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n.rfind("step_", 0) != 0 || !fs::exists(e.path() / "state.json")) continue;
    if (!best || n > best->filename().string()) best = e.path();
  }
  return best;
}

struct Validation {
  double ge_mean = -1, ge_median = -1, recall[4] = {0, 0, 0, 0};
  size_t pairs = 0, registered = 0;
};

struct ValPair {
  std::shared_ptr<const recon::GeoReference> ref;  // shared by the queries of one tile
  cv::Mat query;
  io::LatLonMap truth;
};

Validation validate(const std::vector<std::unique_ptr<ValPair>>& pairs, std::shared_ptr<const model::Mast3rNet> net,
                    int long_side, int threads) {
  Validation v;
  pipeline::RegisterOptions ro;
  ro.method = "pointmap-anchored";
  ro.backbone_instance = model::make_mast3r_backbone(std::move(net), long_side, threads);
  std::vector<double> errors;
  const double thresholds[4] = {20, 30, 40, 50};
  for (const auto& p : pairs) {
    ++v.pairs;
    const pipeline::RegisterResult r = pipeline::register_query(p->query, *p->ref, &p->truth, ro);
    if (!r.ok) continue;
    try {
      const double e = eval::evaluate_dense(p->truth, r.latlon).median_m;
      errors.push_back(e);
      for (int k = 0; k < 4; ++k) v.recall[k] += e <= thresholds[k] ? 1 : 0;
    } catch (const Error&) {  // no overlapping valid pixels: a miss
    }
  }
  v.registered = errors.size();
  for (double& r : v.recall) r = v.pairs ? 100.0 * r / double(v.pairs) : 0;
  if (!errors.empty()) {
    double s = 0;
    for (double e : errors) s += e;
    v.ge_mean = s / double(errors.size());
    v.ge_median = eval::numpy_median(errors);
  }
  return v;
}

// The CSV logs keep only rows before `step` on resume (a crash may have logged steps past the
// checkpoint, or half a line). Returns the last kept row's last column (the training log's seconds,
// which a resumed run goes on from), 0 when there is none.
double truncate_log(const fs::path& path, int64_t step) {
  if (!fs::exists(path)) return 0;
  std::ifstream in(path);
  std::string line, kept;
  double last = 0;
  if (std::getline(in, line)) kept = line + "\n";  // the header
  while (std::getline(in, line)) {
    const auto comma = line.find(',');
    if (comma == std::string::npos) continue;
    try {
      if (std::stoll(line.substr(0, comma)) < step && std::count(line.begin(), line.end(), ',') >= 3) {
        kept += line + "\n";
        last = std::stod(line.substr(line.rfind(',') + 1));
      }
    } catch (const std::logic_error&) {
    }
  }
  write_text_atomically(path.string(), kept);
  return last;
}

}  // namespace

TrainReport run_training(const TrainOptions& o, const TrainHooks& hooks) {
  if (o.out.empty()) fail("train needs --out DIR");
  if (o.data.empty()) fail("train needs at least one --data DIR");
  if (o.steps <= 0 || o.batch <= 0 || o.accum <= 0) fail("--steps, --batch and --accum must be positive");
  if (o.long_side < 32 || o.long_side % 16) fail("--size must be a multiple of 16, at least 32");
  if (!(o.lr > 0) || !std::isfinite(o.lr)) fail("--lr must be a positive number");
  if (o.checkpoint_every < 1) fail("--checkpoint-every must be at least 1 (steps)");
  if (o.warmup < 0 || o.val_every < 0 || o.epoch_pairs < 0 || o.val_max < 0)
    fail("--warmup, --val-every, --epoch-pairs and --val-max must not be negative");
  if (!(o.crop_min > 0 && o.crop_min <= 1)) fail("--crop-min must be in (0, 1]");
  if (!(o.jitter >= 0 && o.jitter < 1)) fail("--jitter must be in [0, 1)");
  if (!(o.clip >= 0) || !(o.weight_decay >= 0) || !(o.beta1 >= 0 && o.beta1 < 1) || !(o.beta2 >= 0 && o.beta2 < 1))
    fail("--clip and --weight-decay must not be negative, and the betas must be in [0, 1)");
  const torch::Device device = model::parse_device(o.device);
  if (o.amp && !device.is_cuda()) fail("--amp (bfloat16 autocast) needs a CUDA device (--device cuda)");
  model::set_torch_threads(o.threads);
  const std::unique_ptr<DataParallel> dp = DataParallel::from_environment();
  const int rank = dp ? dp->rank() : 0, world = dp ? dp->world_size() : 1;
  const bool lead = rank == 0;
  const fs::path out(o.out);
  ensure_directory(out.string());
  if (fs::is_directory(out / "checkpoints")) remove_stale_temporaries((out / "checkpoints").string());  // a killed save's
  // Every rank checks (each would otherwise wait for rank 0 at the rendezvous); rank 0 writes the log
  // only after every rank has passed this, at the first broadcast.
  if (const auto existing = newest_checkpoint(out); !o.resume && (existing || fs::exists(out / "train_log.csv")))
    fail(out.string(), "holds a training run already" +
                           (existing ? " (" + existing->filename().string() + ")" : std::string()) +
                           ": give --resume to go on with it, or another --out (a new run would overwrite its logs and "
                           "checkpoints)");
  const geo::EarthModel earth = geo::EarthModel::parse(o.earth);

  // ---- data
  std::vector<PairFiles> pairs;
  std::vector<std::vector<size_t>> by_source;
  std::vector<double> weights;
  for (const DataSource& s : o.data) {
    if (!(s.weight > 0)) fail(s.dir, "a data source needs a positive weight");
    std::vector<PairFiles> p = list_pairs(s.dir, o.split);
    if (p.empty()) fail(s.dir, "no training pairs in split '" + o.split + "'");
    by_source.emplace_back();
    for (auto& f : p) {
      by_source.back().push_back(pairs.size());
      pairs.push_back(std::move(f));
    }
    weights.push_back(s.weight);
  }
  PairLoader loader(earth, 2 * o.long_side);
  std::vector<LoadedPair> loaded(pairs.size());
  {
    Progress progress("train: loading pairs", pairs.size(), o.progress && lead);
    for (size_t i = 0; i < pairs.size(); ++i) {
      try {
        loaded[i] = loader.load(pairs[i]);
      } catch (const Error& e) {
        fail(std::string("unreadable training sample: ") + e.what());
      }
      size_t valid = 0;
      for (const auto& p : loaded[i].query_pts) valid += p.allFinite();
      if (valid == 0) fail(pairs[i].query_npz, "training sample has no valid ground-truth pixel");
      progress.advance();
    }
    progress.finish();
  }
  const int64_t epoch_len = o.epoch_pairs > 0 ? o.epoch_pairs : int64_t(pairs.size());
  EpochPlan plan(by_source, weights, epoch_len, o.seed);
  const int64_t global_batch = int64_t(o.batch) * world;
  const int64_t samples_per_step = global_batch * o.accum;
  const int64_t steps_per_epoch = std::max<int64_t>(1, (epoch_len + samples_per_step - 1) / samples_per_step);
  const SampleOptions so{o.long_side, o.crop_min, o.jitter};

  // Validation pairs (rank 0 only): full-resolution references and ground truth, kept in memory.
  std::vector<std::unique_ptr<ValPair>> val;
  if (lead) {
    const std::string vdir = o.val_data.empty() ? o.data.front().dir : o.val_data;
    std::vector<PairFiles> vp;
    try {
      vp = list_pairs(vdir, o.val_split);
    } catch (const Error&) {
      if (!o.val_data.empty()) throw;  // no held-out split in the training data: no validation
    }
    if (o.val_data.empty() && !vp.empty() && (o.split == "all" || o.split == o.val_split || o.val_split == "all"))
      std::fprintf(stderr, "train: the validation pairs (split '%s') are among the training pairs (split '%s'): its "
                           "GE measures fitting, not generalisation (give --val-data or --val-split)\n",
                   o.val_split.c_str(), o.split.c_str());
    if (o.val_max > 0 && int(vp.size()) > o.val_max) vp.resize(size_t(o.val_max));
    std::map<std::string, std::shared_ptr<const recon::GeoReference>> refs;
    for (const PairFiles& f : vp) {
      auto v = std::make_unique<ValPair>();
      auto& ref = refs[f.reference];
      if (!ref) ref = std::make_shared<const recon::GeoReference>(load_reference(f, earth));
      v->ref = ref;
      v->query = io::read_image_bgr(f.query_image);
      v->truth = io::read_ground_truth_npz(f.query_npz, earth, true);
      val.push_back(std::move(v));
    }
  }

  // ---- network and optimiser
  torch::manual_seed(o.seed);
  std::shared_ptr<model::Mast3rNet> net;
  if (o.init.empty()) {
    const bool preset = o.config.find('(') == std::string::npos;
    net = std::make_shared<model::Mast3rNet>(preset ? model::preset_config(o.config) : model::parse_mast3r_config(o.config),
                                             device);
  } else {  // a converted checkpoint (tools/convert_checkpoint.py) or one of ours
    net = std::make_shared<model::Mast3rNet>(model::Mast3rNet::load(o.init, device));
  }
  std::vector<Tensor> decay, no_decay, trainable;
  for (const auto& [name, t] : net->parameters()) {
    const bool train_it = !frozen(name, o.freeze) && name != "mask_token";
    t.set_requires_grad(train_it);
    if (!train_it) continue;
    (t.dim() >= 2 ? decay : no_decay).push_back(t);  // no weight decay on biases and norms (as DUSt3R)
    trainable.push_back(t);
  }
  for (const std::string& f : o.freeze) {
    bool any = false;
    for (const auto& [name, t] : net->parameters()) any = any || frozen(name, {f});
    if (!any) fail("--freeze " + f + ": no parameter is named so or starts so (encoder, decoder, heads, or a prefix)");
  }
  if (trainable.empty()) fail("--freeze leaves nothing to train");
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(decay, std::make_unique<torch::optim::AdamWOptions>(
                                 torch::optim::AdamWOptions(o.lr).betas({o.beta1, o.beta2}).weight_decay(o.weight_decay)));
  groups.emplace_back(no_decay, std::make_unique<torch::optim::AdamWOptions>(
                                    torch::optim::AdamWOptions(o.lr).betas({o.beta1, o.beta2}).weight_decay(0.0)));
  torch::optim::AdamW optimizer(groups, torch::optim::AdamWOptions(o.lr).betas({o.beta1, o.beta2}));

  nlohmann::json meta_options = {
      {"config", o.config},  {"init", o.init},     {"split", o.split},       {"steps", o.steps},
      {"batch", o.batch},    {"accum", o.accum},   {"world_size", world},    {"lr", o.lr},
      {"warmup", o.warmup},  {"weight_decay", o.weight_decay}, {"clip", o.clip}, {"size", o.long_side},
      {"alpha", o.alpha},    {"norm", o.norm},     {"seed", o.seed},         {"crop_min", o.crop_min},
      {"jitter", o.jitter},  {"freeze", o.freeze}, {"beta1", o.beta1}, {"beta2", o.beta2},
      {"min_lr_ratio", o.min_lr_ratio}, {"epoch_pairs", o.epoch_pairs}};
  nlohmann::json sources = nlohmann::json::array();
  for (const auto& s : o.data)  // as absolute paths: a resume from another working folder is the same data
    sources.push_back({{"dir", fs::weakly_canonical(fs::absolute(s.dir)).string()}, {"weight", s.weight}});
  meta_options["data"] = sources;
  int64_t start = 0;
  TrainReport rep;
  rep.world_size = world;
  rep.rank = rank;
  if (o.resume) {
    if (const auto ck = newest_checkpoint(out)) {
      const auto state = io::read_json((*ck / "state.json").string());
      start = state.at("step").get<int64_t>();
      if (start > o.steps)
        fail(ck->string(), "is at step " + std::to_string(start) + ", past --steps " + std::to_string(o.steps) +
                               " (give --steps of at least that)");
      // The run's own options (checkpoints since they were recorded): another value would change the
      // run halfway without a word in its metadata. --steps may grow; the schedule follows it.
      if (state.contains("options")) {
        std::string changed;
        // Data folders as absolute paths, as meta_options has them (older checkpoints kept them as typed).
        const auto same_dirs = [](nlohmann::json j) {
          if (j.is_array())
            for (auto& d : j)
              if (d.contains("dir") && d["dir"].is_string())
                d["dir"] = fs::weakly_canonical(fs::absolute(d["dir"].get<std::string>())).string();
          return j;
        };
        for (const auto& [key, was_given] : state["options"].items()) {
          if (key == "steps" || key == "init") continue;
          const nlohmann::json was = key == "data" ? same_dirs(was_given) : was_given;
          const nlohmann::json now = meta_options.value(key, nlohmann::json());
          if (now != was) changed += (changed.empty() ? "" : "; ") + key + " " + was.dump() + " -> " + now.dump();
        }
        if (!changed.empty())
          fail(ck->string(), "was trained with other options than these: " + changed +
                                 " (give the run's own to resume it, or start a new --out with --init " +
                                 (*ck / "model.safetensors").string() + ")");
        const int64_t was_steps = state["options"].value("steps", o.steps);
        if (was_steps != o.steps && lead)
          std::fprintf(stderr, "train: --steps %lld instead of the run's %lld: the learning-rate schedule is now "
                               "the one for %lld steps (at step %lld: %.3g instead of %.3g)\n",
                       (long long)o.steps, (long long)was_steps, (long long)o.steps, (long long)start,
                       learning_rate(o, start), [&] { TrainOptions w = o; w.steps = was_steps; return learning_rate(w, start); }());
      }
      const model::Mast3rNet saved = model::Mast3rNet::load((*ck / "model.safetensors").string(), device);
      if (saved.config().constructor_string() != net->config().constructor_string())
        fail(ck->string(), "checkpoint has another network configuration than this run");
      std::map<std::string, Tensor> values(saved.parameters().begin(), saved.parameters().end());
      net->assign(values, (*ck / "model.safetensors").string());
      torch::serialize::InputArchive in;
      try {
        in.load_from((*ck / "optimizer.pt").string(), device);
        optimizer.load(in);
      } catch (const c10::Error& e) {
        fail((*ck / "optimizer.pt").string(), "unreadable optimiser state");
      }
      rep.skipped_steps = state.value("skipped_steps", int64_t(0));
      if (lead) std::fprintf(stderr, "train: resuming from %s (step %lld)\n", ck->string().c_str(), (long long)start);
    } else if (lead) {
      std::fprintf(stderr, "train: no checkpoint in %s to resume: starting from step 0\n", out.string().c_str());
    }
  }
  if (dp) dp->broadcast(net->parameter_list());  // every process starts from rank 0's weights
  rep.start_step = start;

  const fs::path log_path = out / "train_log.csv", val_path = out / "val_log.csv";
  double seconds_before = 0;  // the training time the log holds already (a resumed run's)
  if (lead) {
    seconds_before = truncate_log(log_path, start);
    truncate_log(val_path, start + 1);
    if (!fs::exists(log_path)) write_text_atomically(log_path.string(), "step,epoch,lr,loss,regression,grad_norm,skipped,seconds\n");
    if (!fs::exists(val_path))
      write_text_atomically(val_path.string(), "step,epoch,pairs,registered,ge_mean_m,ge_median_m,r20,r30,r40,r50\n");
  }
  std::ofstream log, vlog;  // rank 0 only: another rank opening them could create them header-less
  if (lead) log.open(log_path, std::ios::app), vlog.open(val_path, std::ios::app);

  auto save_weights = [&](const fs::path& path, int64_t step, const Validation* v) {
    std::map<std::string, std::string> meta{{"train_long_side", std::to_string(o.long_side)},
                                            {"train_step", std::to_string(step)},
                                            {"train_options", meta_options.dump()}};
    if (v && v->ge_mean >= 0) meta["train_val"] = nlohmann::json{{"ge_mean_m", v->ge_mean}, {"r20", v->recall[0]}}.dump();
    net->save(path.string(), meta);
  };
  auto save_checkpoint = [&](int64_t step) {
    const fs::path dir = out / "checkpoints";
    ensure_directory(dir.string());
    const fs::path tmp = dir / temporary_name(step_name(step));
    fs::remove_all(tmp);
    fs::create_directories(tmp);
    save_weights(tmp / "model.safetensors", step, nullptr);
    torch::serialize::OutputArchive archive;
    optimizer.save(archive);
    // Through a writer of our own whose errors are checked after: libtorch's file writer reports a
    // full disk from a destructor, which aborts the process. (Not through memory: the full network's
    // optimiser state is gigabytes.)
    const std::string opt_path = (tmp / "optimizer.pt").string();
    std::FILE* f = std::fopen(opt_path.c_str(), "wb");
    if (!f) fail(opt_path, "cannot create it");
    bool write_failed = false;
    archive.save_to([&](const void* data, size_t n) -> size_t {
      if (!write_failed && std::fwrite(data, 1, n, f) != n) write_failed = true;
      return n;  // a short count would make libtorch throw from its destructor
    });
    if (std::fflush(f) != 0 || std::ferror(f)) write_failed = true;
    if (std::fclose(f) != 0) write_failed = true;
    if (write_failed) fail(opt_path, "write failed (disk full?)");
    io::write_json((tmp / "state.json").string(),
                   {{"step", step}, {"skipped_steps", rep.skipped_steps}, {"options", meta_options}});
    const fs::path final_dir = dir / step_name(step);
    fs::remove_all(final_dir);
    fs::rename(tmp, final_dir);
    std::vector<std::pair<int64_t, fs::path>> old;  // keep the newest two by step, this one always
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string n = e.path().filename().string();
      if (n.rfind("step_", 0) != 0 || e.path() == final_dir) continue;
      try {
        old.emplace_back(std::stoll(n.substr(5)), e.path());
      } catch (const std::logic_error&) {
      }
    }
    std::sort(old.begin(), old.end());
    for (size_t i = 0; i + 1 < old.size(); ++i) fs::remove_all(old[i].second);
  };

  if (start == o.steps) {  // a finished run resumed: nothing to train
    if (lead) std::fprintf(stderr, "train: the run is at step %lld = --steps already; nothing to train\n", (long long)start);
    rep.model_path = (out / "model.safetensors").string();
    // Killed after its last checkpoint and before the final weights: they are the checkpoint's.
    if (lead && !fs::exists(rep.model_path)) save_weights(rep.model_path, o.steps, nullptr);
    return rep;
  }

  // ---- the loop
  auto make_micro = [&](int64_t micro) {
    std::vector<Sample> s;
    for (int k = 0; k < o.batch; ++k) {
      const int64_t n = micro * global_batch + rank + int64_t(k) * world;  // this process's share
      s.push_back(make_sample(loaded[plan.pair_of(n)], so, mix(o.seed ^ 0x5EED, uint64_t(n))));
    }
    return collate(s);
  };
  BatchQueue queue(make_micro, start * o.accum, o.steps * o.accum, o.workers);
  Progress progress("train", size_t(o.steps - start), o.progress && lead, 10.0);
  const auto t0 = std::chrono::steady_clock::now();
  int consecutive_bad = 0;
  Validation last_val;
  double loss_sum = 0;
  int64_t loss_n = 0;
  for (int64_t step = start; step < o.steps; ++step) {
    const double lr = learning_rate(o, step);
    for (auto& g : optimizer.param_groups()) static_cast<torch::optim::AdamWOptions&>(g.options()).lr(lr);
    optimizer.zero_grad();
    double loss_value = 0, regression = 0;
    for (int a = 0; a < o.accum; ++a) {
      Batch b = queue.take(step * o.accum + a);
      if (hooks.before_forward) hooks.before_forward(step, b.query, b.ref);
      if (o.amp) {  // the forward in bfloat16 where autocast allows it; the loss in float32
        at::autocast::set_autocast_gpu_dtype(at::kBFloat16);
        at::autocast::set_enabled(true);
      }
      model::PairOutput y = net->forward(b.ref.to(device), b.query.to(device));
      if (o.amp) {
        at::autocast::set_enabled(false);
        at::autocast::clear_cache();
        for (model::ViewOutput* v : {&y.view1, &y.view2}) {
          v->pts3d = v->pts3d.to(torch::kFloat32);
          if (v->conf.defined()) v->conf = v->conf.to(torch::kFloat32);
        }
      }
      if (!y.view1.conf.defined()) fail("the network has no confidence output; the confidence loss needs one");
      const LossParts l = confidence_loss(y.view1.pts3d, y.view1.conf, b.ref_pts.to(device), b.ref_valid.to(device),
                                          y.view2.pts3d, y.view2.conf, b.query_pts.to(device),
                                          b.query_valid.to(device), o.alpha, o.norm);
      (l.loss / double(o.accum)).backward();
      loss_value += l.loss.item<double>() / o.accum;
      regression += l.regression / o.accum;
    }
    const std::vector<Tensor> grads = gradients_of(trainable);
    if (dp) {
      Tensor lv = torch::tensor({loss_value, regression}, torch::kFloat64);
      dp->average({lv});
      loss_value = lv[0].item<double>(), regression = lv[1].item<double>();
      dp->average(grads);
    }
    // The total norm before clipping; with --clip 0 nothing is scaled. A non-finite norm leaves
    // the gradients non-finite, and the step is skipped below.
    const double norm =
        torch::nn::utils::clip_grad_norm_(trainable, o.clip > 0 ? o.clip : std::numeric_limits<double>::infinity());
    const bool finite = std::isfinite(loss_value) && std::isfinite(norm);
    if (finite) {
      optimizer.step();
      consecutive_bad = 0;
      loss_sum += loss_value, ++loss_n;
      if (step == start) rep.first_loss = loss_value;
      rep.last_loss = loss_value;
    } else {
      ++rep.skipped_steps;
      if (lead) std::fprintf(stderr, "train: step %lld skipped: non-finite %s\n", (long long)step, std::isfinite(loss_value) ? "gradient" : "loss");
      if (++consecutive_bad >= o.max_skipped)
        fail("training diverged: " + std::to_string(consecutive_bad) +
             " consecutive steps with a non-finite loss or gradient (lower --lr, or check the data)");
    }
    const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const int64_t epoch = step / steps_per_epoch;
    if (lead) {
      char line[256];
      std::snprintf(line, sizeof line, "%lld,%lld,%.6g,%.6g,%.6g,%.6g,%d,%.2f\n", (long long)step, (long long)epoch, lr,
                    loss_value, regression, norm, finite ? 0 : 1, seconds_before + secs);
      log << line << std::flush;
      char note[96];
      std::snprintf(note, sizeof note, "loss %.4f  %.2f steps/s", loss_n ? loss_sum / loss_n : 0.0,
                    double(step - start + 1) / std::max(1e-9, secs));
      progress.advance(1, note);
      if (step % 50 == 49) loss_sum = 0, loss_n = 0;
    }
    const bool epoch_end = (step + 1) % steps_per_epoch == 0 || step + 1 == o.steps;
    const bool do_val = o.val_every > 0 ? ((step + 1) % o.val_every == 0 || step + 1 == o.steps) : epoch_end;
    if (lead && do_val && !val.empty()) {
      last_val = validate(val, net, o.long_side, o.threads);
      char line[256];
      std::snprintf(line, sizeof line, "%lld,%lld,%zu,%zu,%.3f,%.3f,%.1f,%.1f,%.1f,%.1f\n", (long long)(step + 1),
                    (long long)epoch, last_val.pairs, last_val.registered, last_val.ge_mean, last_val.ge_median,
                    last_val.recall[0], last_val.recall[1], last_val.recall[2], last_val.recall[3]);
      vlog << line << std::flush;
      if (o.progress)
        std::fprintf(stderr, "validation at step %lld: GE %.2f m (median %.2f), R@20 %.1f%%, %zu of %zu registered\n",
                     (long long)(step + 1), last_val.ge_mean, last_val.ge_median, last_val.recall[0], last_val.registered,
                     last_val.pairs);
    }
    if (lead && ((step + 1) % o.checkpoint_every == 0 || step + 1 == o.steps)) save_checkpoint(step + 1);
    if (dp && (step + 1) % o.checkpoint_every == 0) dp->barrier();
  }
  progress.finish();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  rep.steps_done = o.steps - start;
  rep.seconds = secs;
  rep.steps_per_s = rep.steps_done / std::max(1e-9, secs);
  rep.model_path = (out / "model.safetensors").string();
  if (last_val.ge_mean >= 0) rep.val_ge_m = last_val.ge_mean, rep.val_r20 = last_val.recall[0];
  if (lead) save_weights(rep.model_path, o.steps, last_val.pairs ? &last_val : nullptr);
  if (dp) dp->barrier();
  return rep;
}

}  // namespace skyreg::train
