// `phonemenet data synth`: the synthetic COMOCAP-style corpus generator
// (datasets/synthetic/corpus_writer.h). Prints a JSON summary on stdout.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdlib>
#include <iostream>
#include <memory>

#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/cli/cli.h"

namespace phonemenet::cli {

namespace commands_synth_detail {

struct SynthArgs {
  std::string kind = "multi";
  synth::SynthOptions options;
  bool no_audio = false;
  int rate = 60;
};

}  // namespace commands_synth_detail

void add_data_synth_command(CLI::App& data, Context& ctx) {
  auto args = std::make_shared<commands_synth_detail::SynthArgs>();
  synth::SynthOptions& o = args->options;
  CLI::App* synth = data.add_subcommand(
      "synth", "Generate a synthetic COMOCAP-style corpus (Live Link Face CSV + TextGrid + WAV, or meshes)");
  synth->add_option("--out", o.out, "Output directory (absent, empty, or a previous synth output)")
      ->required();
  synth->add_option("--kind", args->kind, "multi (subjects/<s>/<utt>.csv) | single (mesh sequences)")
      ->check(CLI::IsMember({"multi", "single"}))
      ->capture_default_str();
  CLI::Option* subjects = synth->add_option("--subjects", o.subjects, "Number of subjects (multi; single: 1)")
                              ->check(CLI::Range(1, 999))
                              ->capture_default_str();
  synth->add_option("--sentences", o.sentences, "Sentences per subject (default 60 multi, 8 single)")
      ->check(CLI::Range(1, 100000));
  synth->add_option("--rig", o.rig, "Rig: 'procedural', an ICT-FaceKit folder or a manifest .yaml")
      ->capture_default_str();
  synth->add_option("--seed", o.seed, "Random seed (same seed and options: byte-identical output)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  synth->add_option("--held-out", o.held_out_fraction, "Share of sentences held out for val + test")
      ->check(CLI::Range(0.0, 0.9))
      ->capture_default_str();
  synth->add_option("--rate", args->rate, "Motion frame rate in Hz: 60 (like COMOCAP's source) or 30")
      ->check(CLI::IsMember({60, 30}))
      ->capture_default_str();
  synth
      ->add_option(
          "--mesh-format", o.mesh_format,
          "single: npy (one <utt>.npy [F, V, 3]) | obj | ply (a folder of frame files per utterance)")
      ->check(CLI::IsMember({"npy", "obj", "ply"}))
      ->capture_default_str();
  synth->add_flag(
      "--defects", o.defects,
      "multi: write capture defects (tracking-loss rows, dropped frames, values slightly above 1)");
  synth
      ->add_option("--take-variation", o.take_variation,
                   "Style variation per take (energy, jaw, spread, smile, brows) around each subject's "
                   "style: 0 = one fixed style per subject, 1 = about the spread between subjects")
      ->check(CLI::Validator(
          [](std::string& v) -> std::string {
            char* end = nullptr;
            const double x = std::strtod(v.c_str(), &end);
            if (end == v.c_str() || *end != '\0' || !std::isfinite(x) || x < 0)
              return "expected a finite number >= 0, got " + v;
            return "";
          },
          ">=0"))
      ->capture_default_str();
  synth->add_flag("--force", o.force, "Write into a non-empty folder that is not a synth output");
  synth->add_flag("--no-audio", args->no_audio, "Do not write the .wav files");
  synth->callback([&ctx, args, subjects] {
    const bool subjects_given = subjects->count() > 0;
    ctx.action = [args, subjects_given] {
      synth::SynthOptions options = args->options;
      if (args->kind == "single" && !subjects_given) options.subjects = 1;
      options.kind = args->kind == "single" ? synth::CorpusKind::kSingle : synth::CorpusKind::kMulti;
      options.audio = !args->no_audio;
      options.fps = args->rate;
      const synth::SynthSummary summary = synth::synthesize_corpus(options);
      std::cout << summary.to_json().dump() << "\n";
      std::cout.flush();
      return 0;
    };
  });
}

}  // namespace phonemenet::cli
