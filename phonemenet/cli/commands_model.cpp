// `phonemenet model summary --config CFG [--vertices V] [--subjects N] [--frames T] [--set k=v]...`:
// the module tree with parameter counts (trainable / frozen) and the estimated GFLOP of one
// training step of each stage, as JSON on stdout (a readable tree on stderr).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/bench/bench.h"
#include "phonemenet/cli/cli.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/train/family.h"

namespace phonemenet::cli {

namespace commands_model_detail {

struct SummaryArgs {
  std::string config;
  std::vector<std::string> overrides;
  int64_t vertices = 0;  // 0 = model.vqvae.vertices
  int64_t subjects = 1;
  int64_t frames = 0;  // 0 = data.max_frames
};

nlohmann::json tree_json(const ModuleNode& n) {
  nlohmann::json j = {{"parameters", n.counts.total},
                      {"trainable", n.counts.trainable},
                      {"frozen", n.counts.frozen()},
                      {"name", n.name},
                      {"type", n.type}};
  if (!n.children.empty()) {
    nlohmann::json children = nlohmann::json::array();
    for (const ModuleNode& c : n.children) children.push_back(tree_json(c));
    j["children"] = children;
  }
  return j;
}

void print_tree(const nlohmann::json& j, int indent) {
  std::cerr << std::string(static_cast<size_t>(indent), ' ') << j["name"].get<std::string>() << " ("
            << j["type"].get<std::string>() << "): " << j["parameters"].get<int64_t>() << " params, "
            << j["trainable"].get<int64_t>() << " trainable, " << j["frozen"].get<int64_t>() << " frozen\n";
  if (j.contains("children"))
    for (const auto& c : j["children"]) print_tree(c, indent + 2);
}

int run_summary(const SummaryArgs& args) {
  const ExperimentConfig cfg = load_experiment(args.config, args.overrides);
  const int64_t vertices = args.vertices > 0 ? args.vertices : cfg.model.vqvae.options.vertices();
  if (vertices < 1)
    throw ConfigError("model summary: give --vertices (model.vqvae.vertices is 0 = taken from the data)");
  PhonemeNetOptions opts = phonemenet_options(cfg.model, vertices, args.subjects);
  PhonemeNet net(opts);
  // A summary needs no weights: a configured encoder file that is absent is reported (and what makes
  // it), the shapes and counts are the same without it. `train` refuses it as before.
  const TextEncoderSection& te = cfg.model.text_encoder;
  nlohmann::json te_info;
  if (!te.weights.empty() && !std::filesystem::exists(te.weights)) {
    te_info = {{"file", te.weights},
               {"present", false},
               {"note",
                "absent: make it with `phonemenet pretrain encoder` (see the config's header) or "
                "scripts/convert_speechbrain_fastspeech2.py; training refuses to start without it"}};
    spdlog::warn(
        "model summary: model.text_encoder.weights {} is absent (counted without it; train needs it)",
        quote(te.weights));
  } else {
    te_info = load_text_encoder_weights(*net->text_encoder, te);
  }
  const PhonemeNetOptions& o = net->options;  // with the derived aligner/modulation sizes
  VqVae vq_model(o.vqvae);
  const double t = static_cast<double>(args.frames > 0 ? args.frames : cfg.data.max_frames);
  const double s = std::max(1.0, std::round(t / 3));  // ~3 frames per phone at 30 fps
  const bench::StepGflop gflop = bench::step_gflop(o, cfg.model.text_encoder.frozen, t);
  nlohmann::json j;
  j["config"] = args.config;
  j["vertices"] = vertices;
  j["subjects"] = args.subjects;
  j["mode"] = subject_mode_name(o.mode());
  j["use_vq_prior"] = o.use_vq_prior();
  j["text_encoder"] = {{"weights", te_info.is_null() ? nlohmann::json(nullptr) : te_info},
                       {"frozen", cfg.model.text_encoder.frozen}};
  j["stage1"] = tree_json(module_tree("vqvae", *vq_model, 2));
  j["stage2"] = tree_json(module_tree("phonemenet", *net, 2));
  j["gflop"] = {{"frames", static_cast<int64_t>(t)},
                {"phones", static_cast<int64_t>(s)},
                {"stage1_step", gflop.stage1},
                {"stage2_step", gflop.stage2},
                {"note",
                 "analytic count of matmul/conv/attention FLOPs (multiply-add = 2), batch 1; backward = 2x "
                 "forward for trained parts, 1x (input gradient) for the frozen VQ decoder"}};
  print_tree(j["stage1"], 0);
  print_tree(j["stage2"], 0);
  std::cout << j.dump(2) << "\n";
  return 0;
}

}  // namespace commands_model_detail

void add_model_commands(CLI::App& app, Context& ctx) {
  CLI::App* model = app.add_subcommand("model", "Inspect model configurations");
  model->require_subcommand(1);
  CLI::App* summary = model->add_subcommand("summary", "Module tree, parameter counts, GFLOP per step");
  auto args = std::make_shared<commands_model_detail::SummaryArgs>();
  summary->add_option("--config", args->config, "Experiment config (YAML)")->required();
  summary->add_option("--vertices", args->vertices, "Mesh vertices V (default: model.vqvae.vertices)");
  summary->add_option("--subjects", args->subjects, "Rows of the subject table (multi mode)")
      ->capture_default_str();
  summary->add_option("--frames", args->frames, "Frames per training sequence (default: data.max_frames)");
  summary->add_option("--set", args->overrides, "Override a config key (key.path=value)");
  summary->callback(
      [&ctx, args] { ctx.action = [args] { return commands_model_detail::run_summary(*args); }; });
}

}  // namespace phonemenet::cli
