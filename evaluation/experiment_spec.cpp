// `experiment run`'s spec and the configs it layers (experiment_runner_internal.h).
#include <algorithm>
#include <cmath>
#include <filesystem>

#include "evaluation/experiment_runner_internal.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/family.h"

namespace phonemenet {
namespace experiment_runner_detail {

std::string spec_path(const std::string& dir, const std::string& p) {
  return fs::absolute(fs::path(dir) / p).lexically_normal().string();
}

void read_synth(ConfigReader r, SynthSpec& s) {
  s.kind = r.choice("kind", s.kind, {"multi"});
  s.subjects = r.get<int>("subjects", s.subjects);
  s.sentences = r.get<int>("sentences", s.sentences);
  s.seed = r.get<int64_t>("seed", s.seed);
  s.rate = r.get<int>("rate", s.rate);
  s.held_out = r.get<double>("held_out", s.held_out);
  s.audio = r.get<bool>("audio", s.audio);
  s.take_variation = r.get<double>("take_variation", s.take_variation);
  if (!(s.take_variation >= 0 && std::isfinite(s.take_variation)))
    r.fail("take_variation", "expected a finite number >= 0, got " + std::to_string(s.take_variation));
  // The generator takes an unsigned seed: a negative one would wrap to 2^64 - |seed| silently.
  if (s.seed < 0) r.fail("seed", "expected a seed >= 0, got " + std::to_string(s.seed));
  if (s.subjects < 1 || s.subjects > 999)
    r.fail("subjects", "expected 1..999, got " + std::to_string(s.subjects));
  if (s.sentences < 4 || s.sentences > 100000)
    r.fail("sentences", "expected 4..100000, got " + std::to_string(s.sentences));
  if (s.rate != 30 && s.rate != 60) r.fail("rate", "expected 30 or 60, got " + std::to_string(s.rate));
  if (!(s.held_out > 0 && s.held_out <= 0.9))
    r.fail("held_out", "expected (0, 0.9], got " + std::to_string(s.held_out));
  r.finish();
}

void read_evaluate(ConfigReader r, EvalSpec& e) {
  e.samples = r.get<int64_t>("samples", e.samples);
  e.diversity_pairs = r.get<int64_t>("diversity_pairs", e.diversity_pairs);
  e.plot_sequences = r.get<int64_t>("plot_sequences", e.plot_sequences);
  e.unstressed_mean = r.get<bool>("phoneme_mean_unstressed", e.unstressed_mean);
  if (e.samples < 1 || e.samples > 1000)
    r.fail("samples", "expected 1..1000, got " + std::to_string(e.samples));
  if (e.diversity_pairs < 1) r.fail("diversity_pairs", "expected >= 1");
  if (e.samples > 1 && e.samples != 2 * e.diversity_pairs)
    r.fail("samples", "the paired Diversity needs samples = 2 x diversity_pairs (" +
                          std::to_string(2 * e.diversity_pairs) + "), got " + std::to_string(e.samples));
  if (e.plot_sequences < 0) r.fail("plot_sequences", "expected >= 0");
  r.finish();
}

void read_figures(ConfigReader r, FigureSpec& f) {
  f.enabled = r.get<bool>("enabled", f.enabled);
  f.video = r.get<bool>("video", f.video);
  f.phone = r.get<std::string>("phone", f.phone);
  f.panel = r.get<int>("panel", f.panel);
  if (f.panel < 64 || f.panel > 2048 || f.panel % 2 != 0)
    r.fail("panel", "expected an even number of pixels in 64..2048, got " + std::to_string(f.panel));
  r.finish();
}

std::vector<std::string> map_keys(const YAML::Node& n) {
  std::vector<std::string> keys;
  if (n && n.IsMap())
    for (auto it = n.begin(); it != n.end(); ++it) keys.push_back(it->first.Scalar());
  return keys;
}

Spec load_spec(const std::string& path) {
  if (!fs::is_regular_file(path)) throw ConfigError(path + ": experiment spec not found");
  const ConfigSource src = load_config_file(path);
  Spec s;
  s.file = path;
  s.dir = fs::absolute(path).parent_path().string();
  ConfigReader root(src);
  root.ignore("base");
  SynthSpec synth;
  {
    ConfigReader corpus = root.section("corpus");
    read_synth(corpus.section("synth"), synth);
    corpus.finish();
  }
  EvalSpec eval;
  read_evaluate(root.section("evaluate"), eval);
  FigureSpec figures;
  read_figures(root.section("figures"), figures);
  {
    ConfigReader scales = root.section("scales");
    for (const auto& name : map_keys(src.root["scales"])) {
      ConfigReader sc = scales.section(name);
      ScaleSpec ss;
      ss.config = spec_path(s.dir, sc.required<std::string>("config"));
      if (!fs::is_regular_file(ss.config)) sc.fail("config", "file not found: " + ss.config);
      ss.synth = synth;
      ConfigReader corpus = sc.section("corpus");
      read_synth(corpus.section("synth"), ss.synth);
      corpus.finish();
      ss.evaluate = eval;
      read_evaluate(sc.section("evaluate"), ss.evaluate);
      ss.figures = figures;
      read_figures(sc.section("figures"), ss.figures);
      if (sc.has("sets")) {
        ConfigReader sets = sc.section("sets");
        for (const auto& method : map_keys(src.root["scales"][name]["sets"])) {
          const auto kvs = sets.required<std::vector<std::string>>(method);
          for (const auto& kv : kvs) {
            const std::string key = override_key(kv);
            if (key.empty()) sets.fail(method, "expected key=value, got " + quote(kv));
            for (const char* owned :
                 {"run.dir", "run.seed", "model.vqvae_run", "data.cache_dir", "data.root"})
              if (key == owned)
                sets.fail(method, quote(kv) + ": " + owned + " is set by the experiment runner");
          }
          ss.sets[method] = kvs;
        }
        sets.finish();
      }
      sc.finish();
      s.scales[name] = ss;
      s.scale_names.push_back(name);
    }
    scales.finish();
    if (s.scales.empty())
      root.fail("scales", "at least one scale is required (e.g. small: {config: scales/small.yaml})");
  }
  {
    ConfigReader methods = root.section("methods");
    std::vector<std::string> family_names;  // a method trains one family's final stage (stage 1 is shared)
    for (const ModelFamily& f : model_families()) family_names.push_back(f.name);
    for (const auto& name : map_keys(src.root["methods"])) {
      ConfigReader m = methods.section(name);
      MethodSpec ms;
      ms.name = name;
      if (name == "GT" || name == "zero" || name == "phoneme_mean" || name.rfind("stage1", 0) == 0 ||
          name == "eval" || name.find('/') != std::string::npos || name.empty() || name[0] == '.')
        m.fail("", "the method name " + quote(name) +
                       " is reserved or not a folder name (GT, zero, phoneme_mean, stage1*, eval; no '/')");
      ms.stage = m.choice("stage", "phonemenet", family_names);
      if (const auto o = m.optional<std::string>("config"); o && !o->empty()) {
        ms.overlay = spec_path(s.dir, *o);
        if (!fs::is_regular_file(ms.overlay)) m.fail("config", "file not found: " + ms.overlay);
      }
      ms.diagnose = m.get<bool>("diagnose", false);
      m.finish();
      s.methods.push_back(ms);
    }
    methods.finish();
    if (s.methods.empty()) root.fail("methods", "at least one method is required");
  }
  for (const auto& [scale_name, scale] : s.scales)
    for (const auto& [method, kvs] : scale.sets)
      if (std::none_of(s.methods.begin(), s.methods.end(),
                       [&](const MethodSpec& m) { return m.name == method; }))
        throw ConfigError(src.locate("scales." + scale_name + ".sets." + method).str() + ": scales." +
                          scale_name + ".sets." + method + ": not one of the methods");
  s.reference = root.get<std::string>("reference", s.methods.front().name);
  if (std::none_of(s.methods.begin(), s.methods.end(),
                   [&](const MethodSpec& m) { return m.name == s.reference; }))
    root.fail("reference", "not one of the methods: " + quote(s.reference));
  root.finish();
  return s;
}

// ---------------------------------------------------------------------------------------------
// Configs.

std::string override_key(const std::string& kv) {
  const size_t eq = kv.find('=');
  return eq == std::string::npos ? "" : trim(kv.substr(0, eq));
}

ExperimentConfig layered_config(const Spec& spec, const ScaleSpec& scale, const std::string& overlay,
                                const std::string& name, const std::vector<std::string>& runner_sets,
                                const std::vector<std::string>& user_sets, const std::string& method) {
  YAML::Node doc(YAML::NodeType::Map);
  YAML::Node bases(YAML::NodeType::Sequence);
  bases.push_back(scale.config);
  if (!overlay.empty()) bases.push_back(overlay);
  doc["base"] = bases;
  ConfigSource src = load_config_string(emit_yaml(doc), spec.file + " (" + name + ")", spec.dir);
  if (const auto it = scale.sets.find(method); it != scale.sets.end())
    for (const auto& kv : it->second) apply_override(src, kv);
  for (const auto& kv : runner_sets) apply_override(src, kv);
  for (const auto& kv : user_sets) apply_override(src, kv);
  ExperimentConfig cfg = experiment_from_source(src);
  cfg.source_file = scale.config;
  return cfg;
}

}  // namespace experiment_runner_detail
}  // namespace phonemenet
