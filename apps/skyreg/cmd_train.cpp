// skyreg train: trains the network on synth / SkyReg folders (the loop runs in the torch plugin).
#include <cstdio>
#include <sstream>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/model/plugin_loader.hpp"

namespace skyreg::app {

void add_train_command(CLI::App& app, Runner& run) {
  auto o = std::make_shared<train::TrainOptions>();
  auto data = std::make_shared<std::vector<std::string>>();
  auto freeze = std::make_shared<std::string>();
  auto quiet = std::make_shared<bool>(false);
  CLI::App* s = app.add_subcommand("train", "train the network (confidence-weighted point-map regression)");
  s->add_option("--data", *data, "training data: a synth/build folder (manifest.json) or SkyReg scene folders, "
                                 "DIR[:WEIGHT] (repeatable; weights set each source's share of an epoch)")
      ->required();
  s->add_option("--split", o->split, "manifest split to train on (train, test, all)")->capture_default_str();
  s->add_option("--val-data", o->val_data, "held-out pairs for the per-epoch benchmark (default: the first --data)");
  s->add_option("--val-split", o->val_split, "split of --val-data")->capture_default_str();
  s->add_option("--val-max", o->val_max, "at most this many validation pairs (0: all)")->capture_default_str();
  s->add_option("--config", o->config, "network: a preset (tiny, official) or a constructor string")->capture_default_str();
  s->add_option("--init", o->init, "start from these weights (.safetensors or a PyTorch .pth) instead of scratch");
  s->add_option("--out", o->out, "output folder: model.safetensors, checkpoints/, train_log.csv, val_log.csv")->required();
  s->add_option("--steps", o->steps, "optimiser steps")->capture_default_str();
  s->add_option("--batch", o->batch, "pairs per step and process")->capture_default_str();
  s->add_option("--accum", o->accum, "gradient accumulation (micro-batches per step)")->capture_default_str();
  s->add_option("--lr", o->lr, "peak learning rate (AdamW)")->capture_default_str();
  s->add_option("--min-lr-ratio", o->min_lr_ratio, "final learning rate / peak (cosine)")->capture_default_str();
  s->add_option("--weight-decay", o->weight_decay, "AdamW weight decay (not on biases and norms)")->capture_default_str();
  s->add_option("--beta1", o->beta1, "AdamW beta1")->capture_default_str();
  s->add_option("--beta2", o->beta2, "AdamW beta2")->capture_default_str();
  s->add_option("--warmup", o->warmup, "linear warm-up steps")->capture_default_str();
  s->add_option("--clip", o->clip, "gradient-norm clipping (0: off)")->capture_default_str();
  s->add_option("--size", o->long_side, "network input long side (multiple of 16; the paper uses 512)")->capture_default_str();
  s->add_option("--crop-min", o->crop_min, "random crops keep at least this fraction of each side")->capture_default_str();
  s->add_option("--jitter", o->jitter, "colour jitter strength (0: off)")->capture_default_str();
  s->add_option("--alpha", o->alpha, "weight of -log C in the confidence loss")->capture_default_str();
  s->add_option("--norm", o->norm, "avg_dis (scale-normalised, DUSt3R) or none (metric)")->capture_default_str();
  s->add_option("--epoch-pairs", o->epoch_pairs, "samples per epoch (0: every pair once)")->capture_default_str();
  s->add_option("--val-every", o->val_every, "steps between validations (0: each epoch)")->capture_default_str();
  s->add_option("--checkpoint-every", o->checkpoint_every, "steps between checkpoints")->capture_default_str();
  s->add_flag("--resume", o->resume, "continue from the newest checkpoint in --out");
  s->add_option("--freeze", *freeze, "comma list: encoder, decoder, heads, or parameter-name prefixes");
  s->add_option("--seed", o->seed, "seed of the initialisation, data order and augmentation")->capture_default_str();
  s->add_option("--device", o->device, "cpu or cuda[:N]")->capture_default_str();
  s->add_flag("--amp", o->amp, "bfloat16 autocast (CUDA)");
  s->add_option("--threads", o->threads, "torch threads (0: every core)")->capture_default_str();
  s->add_option("--workers", o->workers, "data-loading threads")->capture_default_str();
  s->add_option("--earth", o->earth, "sphere or wgs84 (synth folders say which in manifest.json)")->capture_default_str();
  s->add_flag("--quiet", *quiet, "no progress bar");
  s->callback([o, data, freeze, quiet, &run] {
    run = [o, data, freeze, quiet] {
      for (const std::string& d : *data) {
        train::DataSource src{d, 1.0};
        const auto colon = d.rfind(':');
        if (colon != std::string::npos && colon + 1 < d.size() &&
            d.find_first_not_of("0123456789.", colon + 1) == std::string::npos) {
          src.dir = d.substr(0, colon);
          const std::string w = d.substr(colon + 1);
          size_t used = 0;
          try {
            src.weight = std::stod(w, &used);
          } catch (const std::logic_error&) {
          }
          if (used != w.size()) fail("--data " + d + ": the weight after ':' must be a number");
        }
        o->data.push_back(src);
      }
      std::stringstream ss(*freeze);
      for (std::string f; std::getline(ss, f, ',');)
        if (!f.empty()) o->freeze.push_back(f);
      o->progress = !*quiet;
      const train::TrainReport r = model::torch_plugin().train(*o);
      if (r.rank != 0) return 0;
      if (r.steps_done == 0) {
        std::printf("nothing trained: the run is at step %lld already -> %s\n", (long long)r.start_step, r.model_path.c_str());
        return 0;
      }
      std::printf("trained steps %lld..%lld in %.1f s (%.2f steps/s, %d process%s), loss %.4f -> %.4f", (long long)r.start_step,
                  (long long)(r.start_step + r.steps_done), r.seconds, r.steps_per_s, r.world_size,
                  r.world_size > 1 ? "es" : "", r.first_loss, r.last_loss);
      if (r.skipped_steps) std::printf(", %lld non-finite steps skipped", (long long)r.skipped_steps);
      if (r.val_ge_m >= 0) std::printf(", validation GE %.2f m, R@20 %.1f%%", r.val_ge_m, r.val_r20);
      std::printf(" -> %s\n", r.model_path.c_str());
      return 0;
    };
  });
}

}  // namespace skyreg::app
