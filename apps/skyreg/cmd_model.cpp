// skyreg model run | info: the native MASt3R network on saved tensors, and what a checkpoint holds.
#include <cstdio>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "skyreg/core/error.hpp"
#include "skyreg/model/checkpoints.hpp"
#include "skyreg/model/plugin_loader.hpp"

namespace skyreg::app {

namespace {
struct ModelCli {
  std::string weights, inputs, out, device = "cpu";
  int threads = 0;
  model::ConvertOptions convert;
};

std::string dims(const std::vector<int64_t>& s) {
  std::string o = "(";
  for (size_t i = 0; i < s.size(); ++i) o += (i ? ", " : "") + std::to_string(s[i]);
  return o + ")";
}
}  // namespace

void add_model_command(CLI::App& app, Runner& run) {
  auto c = std::make_shared<ModelCli>();
  CLI::App* m = app.add_subcommand("model", "the MASt3R network: run it on tensors, describe or convert a checkpoint");
  m->require_subcommand(1);
  CLI::App* r = m->add_subcommand("run", "run a checkpoint on img1/img2 from a safetensors file");
  r->add_option("--weights", c->weights, "checkpoint: .safetensors (configuration in its metadata) or a PyTorch .pth")
      ->required();
  r->add_option("--inputs", c->inputs, "safetensors with img1, img2: (B,3,H,W) float in [-1,1]")->required();
  r->add_option("--out", c->out, "output safetensors (enc1, enc2, view1.*, view2.*)")->required();
  r->add_option("--device", c->device, "cpu or cuda")->capture_default_str();
  r->add_option("--threads", c->threads, "torch threads (0: every core)")->capture_default_str();
  r->callback([c, &run] {
    run = [c] {
      const model::TorchPlugin& torch = model::torch_plugin();
      torch.set_threads(c->threads);
      const model::RunReport rep = torch.run_on_tensors(c->weights, c->inputs, c->out, c->device);
      std::printf("img1 %s, img2 %s: loaded in %.2f s, forward %.3f s -> %s\n", dims(rep.shape1).c_str(),
                  dims(rep.shape2).c_str(), rep.load_s, rep.forward_s, c->out.c_str());
      return 0;
    };
  });
  CLI::App* i = m->add_subcommand("info", "configuration, parameter count and memory of a checkpoint");
  i->add_option("checkpoint,--weights", c->weights, "checkpoint (.safetensors or a PyTorch .pth)")->required();
  i->callback([c, &run] {
    run = [c] {
      const model::WeightsInfo w = model::describe_weights(c->weights);
      const double mb = 1.0 / (1 << 20);
      std::printf("checkpoint     %s (%s, %.1f MB, stored as %s)\n", c->weights.c_str(), w.format.c_str(),
                  w.file_bytes * mb, w.stored_dtypes.c_str());
      std::printf("configuration  %s\n", w.config.constructor_string().c_str());
      std::printf("encoder        %d x %d (%d heads)   decoder %d x %d (%d heads)   DPT %d/%d   descriptors %d\n",
                  w.config.enc_depth, w.config.enc_embed_dim, w.config.enc_num_heads, w.config.dec_depth,
                  w.config.dec_embed_dim, w.config.dec_num_heads, w.config.dpt_feature_dim, w.config.dpt_last_dim,
                  w.config.desc_dim);
      if (w.head_from_shapes) std::printf("               (DPT sizes read from the tensor shapes)\n");
      std::printf("parameters     %lld (encoder %lld, decoders %lld, heads %lld)\n", (long long)w.parameters,
                  (long long)w.encoder_parameters, (long long)w.decoder_parameters, (long long)w.head_parameters);
      std::printf("memory         %.1f MB of float32 weights\n", 4.0 * double(w.parameters) * mb);
      std::printf("layout         every tensor present with the expected shape\n");
      // What skyreg train recorded: the step, the input size it runs at, the last validation.
      const nlohmann::json meta = nlohmann::json::parse(w.metadata_json.empty() ? "{}" : w.metadata_json, nullptr, false);
      if (meta.is_object() && meta.contains("train_step") && meta["train_step"].is_string()) {
        std::string line = "trained        " + meta["train_step"].get<std::string>() + " steps";
        if (meta.contains("train_long_side") && meta["train_long_side"].is_string())
          line += ", at " + meta["train_long_side"].get<std::string>() + " px (--backbone mast3r runs it so)";
        if (meta.contains("train_val") && meta["train_val"].is_string()) {
          const nlohmann::json v = nlohmann::json::parse(meta["train_val"].get<std::string>(), nullptr, false);
          if (v.is_object() && v.contains("ge_mean_m") && v["ge_mean_m"].is_number())
            line += ", validation GE " + std::to_string(v["ge_mean_m"].get<double>()).substr(0, 6) + " m";
        }
        std::printf("%s\n", line.c_str());
      }
      return 0;
    };
  });
  CLI::App* v = m->add_subcommand("convert", "a checkpoint (.pth or .safetensors) to the safetensors file skyreg loads fastest");
  v->add_option("in", c->weights, "checkpoint to read (.pth as released, or .safetensors)")->required();
  v->add_option("out", c->out, "safetensors file to write (atomically)")->required();
  v->add_option("--dtype", c->convert.dtype, "stored precision of float tensors: keep, f32, f16, bf16")
      ->check(CLI::IsMember({"keep", "f32", "f16", "bf16"}))
      ->capture_default_str();
  v->add_option("--model", c->convert.model, "constructor string, for a checkpoint without args.model");
  v->add_option("--head-overrides", c->convert.head_overrides,
                "DPT sizes, e.g. feature_dim=32,last_dim=16,layer_dims=[16,32,64,128] (default: from the tensors)");
  v->callback([c, &run] {
    run = [c] {
      const model::ConvertReport rep = model::convert_checkpoint(c->weights, c->out, c->convert);
      std::printf("%s: %zu tensors, %.1f MB; model = %s\n", c->out.c_str(), rep.tensors, double(rep.bytes) / (1 << 20),
                  rep.model.c_str());
      return 0;
    };
  });
}

}  // namespace skyreg::app
