// `phonemenet data prepare --config CFG`: index, chunk, split, cache.
#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "phonemenet/cli/cli.h"
#include "phonemenet/config/experiment.h"

namespace phonemenet::cli {

namespace prepare_detail {

struct PrepareArgs {
  std::string config;
  std::vector<std::string> overrides;
  bool strict = false;
};

int run_prepare(const PrepareArgs& args) {
  std::vector<std::string> overrides = args.overrides;
  if (args.strict) overrides.push_back("data.strict=true");
  const ExperimentConfig cfg = load_experiment(args.config, overrides);
  const VertexLayout layout = vertex_layout_for(cfg.data);
  const std::string cache = corpus_cache_path(cfg.data, cfg.run.dir);
  spdlog::info("prepare: {} corpus {} -> {}", cfg.data.format, cfg.data.root, cache);
  const PrepareResult r = prepare_corpus(cfg.data, cache, layout);
  nlohmann::json j = corpus_summary_json(r.corpus);
  j["cache"] = r.cache_path;
  j["from_cache"] = r.from_cache;
  if (!r.rebuilt_because.empty()) {
    j["cache_rebuilt_because"] = r.rebuilt_because;
    spdlog::warn("prepare: the cache failed its content check and was rebuilt: {}", r.rebuilt_because);
  }
  std::string text = corpus_summary_text(r.corpus);
  if (!text.empty() && text.back() == '\n') text.pop_back();
  spdlog::info("prepare: {}{}", r.from_cache ? "(cache is up to date) " : "", text);
  if (!r.corpus.skipped.empty())
    spdlog::warn("prepare: skipped {} take(s), utterance(s) or subject(s), each listed above with the reason",
                 r.corpus.skipped.size());
  if (!r.corpus.phone_split_words.empty())
    spdlog::warn("prepare: {} word(s) longer than data.max_frames = {} were split at phone boundaries",
                 r.corpus.phone_split_words.size(), cfg.data.max_frames);
  std::printf("%s\n", j.dump(2).c_str());
  std::fflush(stdout);
  return 0;
}

}  // namespace prepare_detail

void add_data_prepare_command(CLI::App& data, Context& ctx) {
  CLI::App* prepare = data.add_subcommand("prepare", "Index, chunk, split and cache a corpus");
  auto args = std::make_shared<prepare_detail::PrepareArgs>();
  prepare->add_option("--config", args->config, "Experiment config (YAML)")->required();
  prepare->add_option("--set", args->overrides, "Override key.path=value (repeatable)");
  prepare->add_flag("--strict", args->strict,
                    "Same as --set data.strict=true: refuse captures that need repairs instead of repairing");
  prepare->callback([&ctx, args] { ctx.action = [args] { return prepare_detail::run_prepare(*args); }; });
}

}  // namespace phonemenet::cli
