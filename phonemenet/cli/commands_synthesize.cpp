// `phonemenet synthesize` (text -> animation with a trained run) and `phonemenet render` (mesh
// sequences or corpus takes -> MP4 + contact sheet; export/render.h).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <memory>

#include "datasets/rig.h"
#include "phonemenet/cli/cli.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/export/exporters.h"
#include "phonemenet/export/image.h"
#include "phonemenet/export/render.h"
#include "phonemenet/infer/synthesize.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"

namespace phonemenet::cli {

namespace commands_synthesize_detail {

struct RenderArgs {
  std::vector<std::string> inputs;
  std::vector<std::string> labels;
  std::string out, audio, rig, sheet;
  int size = 480;
  int keyframes = 10;
  double fps = 30;
  bool no_overlay = false;
};

int run_render(const RenderArgs& a) {
  namespace fs = std::filesystem;
  if (!a.labels.empty() && a.labels.size() != a.inputs.size()) {
    throw DataError("render: " + std::to_string(a.labels.size()) + " --label for " +
                    std::to_string(a.inputs.size()) + " inputs (give one per input or none)");
  }
  if (a.size < 16 || a.size % 2) throw DataError("render: --size must be even and >= 16");
  find_ffmpeg();
  check_osmesa_available();
  std::vector<RenderTrack> tracks;
  std::vector<PhoneSpan> phones;
  std::string wav = a.audio;
  std::unique_ptr<BlendshapeRig> rig;
  if (!a.rig.empty()) rig = std::make_unique<BlendshapeRig>(BlendshapeRig::load(a.rig));
  for (size_t i = 0; i < a.inputs.size(); ++i) {
    RenderInput in = load_render_input(a.inputs[i], rig.get(), a.fps);
    if (!a.labels.empty()) in.track.label = a.labels[i];
    if (i == 0) {
      phones = in.phones;
      if (wav.empty()) wav = in.wav;
    }
    tracks.push_back(in.track);
  }
  RenderOptions options;
  options.width = options.height = a.size;
  options.fps = a.fps;
  options.overlay = !a.no_overlay;
  const int64_t frames = render_video(tracks, a.out, wav, phones, options);
  std::string sheet = a.sheet;
  if (sheet.empty()) {
    fs::path p(a.out);
    sheet = (p.parent_path() / (p.stem().string() + "_sheet.png")).string();
  }
  write_png(sheet, render_contact_sheet(tracks, phones, a.keyframes, options));
  nlohmann::json labels = nlohmann::json::array();
  for (const RenderTrack& t : tracks) labels.push_back(t.label);
  nlohmann::json out = {{"video", a.out},
                        {"contact_sheet", sheet},
                        {"frames", frames},
                        {"seconds", frames / a.fps},
                        {"fps", a.fps},
                        {"panels", labels},
                        {"audio", wav.empty() ? nlohmann::json(nullptr) : nlohmann::json(wav)},
                        {"size", {a.size * static_cast<int>(tracks.size()), a.size}}};
  std::cout << out.dump() << "\n";
  std::cout.flush();
  return 0;
}

struct SynthArgs {
  std::string run, text, text_file, audio, subject, out, which = "best", latent = "posterior";
  std::string formats = "npy,wav";
  int64_t samples = 1;
  uint64_t seed = 0;
  double temperature = 1.0;
  bool fast = false;
  bool text_given = false;  ///< --text was on the command line (perhaps empty)
  int64_t sweeps = 2, chunk = 50;
};

/// Speech → animation with a run of a speech-driven family (FaceFormer / CodeTalker).
int run_synthesize_audio(const SynthArgs& a, const Context& ctx) {
  ExportOptions eo;
  eo.formats = parse_export_formats(a.formats);
  if (std::find(eo.formats.begin(), eo.formats.end(), "mp4") != eo.formats.end()) {
    find_ffmpeg();
    check_osmesa_available();
  }
  StagedDir staged(a.out);  // the folder appears complete or not at all; checked before any work
  if (staged.contains(a.audio))
    throw DataError("synthesize: --audio " + quote(a.audio) + " lies inside --out " + quote(a.out) +
                    ", which the export replaces whole; choose another --out");
  RunConfig rc;
  rc.threads = ctx.threads;
  rc.seed = static_cast<int64_t>(a.seed);
  setup_runtime(rc);
  const LoadedSpeechRun run = load_speech_run(a.run, "cpu", a.which);
  const nlohmann::json report = synthesize_audio_to_dir(run, a.audio, run.subject_row(a.subject), eo, staged);
  std::cout << report.dump() << "\n";
  std::cout.flush();
  return 0;
}

int run_synthesize(const SynthArgs& a, const Context& ctx) {
  const ModelFamily* family = family_of_run(a.run);
  const bool speech = family && family->input == FamilyInput::kSpeech;
  if (!a.audio.empty()) {
    if (!speech)
      throw DataError(
          "synthesize: --audio drives the audio-driven baselines (faceformer / codetalker runs); " + a.run +
          " is not one (PhonemeNet runs take --text or --text-file)");
    return run_synthesize_audio(a, ctx);
  }
  if (speech)
    throw DataError("synthesize: " + a.run + " is an audio-driven " + family->name +
                    " run: give --audio SPEECH.wav (not --text)");
  if (a.sweeps < 1) throw DataError("synthesize: --sweeps must be >= 1, got " + std::to_string(a.sweeps));
  if (a.chunk < 0) throw DataError("synthesize: --chunk must be >= 0, got " + std::to_string(a.chunk));
  if (a.text_given && trim(a.text).empty())
    throw DataError("synthesize: --text is empty; give the sentence to speak");
  if (a.text.empty() && a.text_file.empty())
    throw DataError("synthesize: give --text, --text-file or --audio");
  std::vector<std::string> texts;
  if (!a.text.empty()) {
    texts.push_back(a.text);
  } else {
    texts = read_text_lines(a.text_file);
  }
  ExportOptions eo;
  eo.formats = parse_export_formats(a.formats);
  const bool video = std::find(eo.formats.begin(), eo.formats.end(), "mp4") != eo.formats.end();
  if (video) {
    find_ffmpeg();
    check_osmesa_available();
  }
  // Everything is written into a hidden sibling folder moved into place at the end: a failure or a
  // kill never leaves new files mixed with an earlier export, or a short video. Checked before any work.
  StagedDir staged(a.out);
  RunConfig rc;
  rc.threads = ctx.threads;
  rc.seed = static_cast<int64_t>(a.seed);
  setup_runtime(rc);
  LoadedRun run = load_run(a.run, "cpu", a.which);
  SynthesisOptions so;
  so.subject(a.subject)
      .samples(a.samples)
      .seed(a.seed)
      .temperature(a.temperature)
      .latent(parse_latent_mode(a.latent))
      .mode(a.fast ? GenerateMode::kFast : GenerateMode::kExact)
      .fast_sweeps(a.sweeps)
      .fast_chunk(a.chunk);
  const nlohmann::json report = synthesize_texts_to_dir(run, texts, so, eo, staged);
  std::cout << report.dump() << "\n";
  std::cout.flush();
  return 0;
}

}  // namespace commands_synthesize_detail

void add_synthesize_command(CLI::App& app, Context& ctx) {
  auto args = std::make_shared<commands_synthesize_detail::SynthArgs>();
  CLI::App* synthesize = app.add_subcommand("synthesize", "Text to facial animation with a trained run");
  synthesize
      ->add_option(
          "--run", args->run,
          "Run directory (a stage-2 `phonemenet/` folder, or a faceformer/codetalker run for --audio)")
      ->required();
  auto* text = synthesize->add_option("--text", args->text, "Text to animate");
  auto* file = synthesize->add_option("--text-file", args->text_file, "One utterance per line");
  auto* audio = synthesize->add_option(
      "--audio", args->audio,
      "Speech (WAV/FLAC; any rate, mixed to mono) driving a faceformer/codetalker run");
  text->excludes(file);
  audio->excludes(text);
  audio->excludes(file);
  synthesize->add_option("--subject", args->subject, "Subject name (multi-subject runs; default: the first)");
  synthesize->add_option("--samples", args->samples, "Stochastic samples K (batched)")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  synthesize->add_flag("--fast", args->fast,
                       "Fast approximate decoding (Jacobi sweeps; ~10x real time, see docs/performance.md)");
  synthesize
      ->add_option("--sweeps", args->sweeps,
                   "--fast: sweeps per chunk (more converge to the scheme's fixed point, which is not exact: "
                   "docs/performance.md)")
      ->capture_default_str();
  synthesize->add_option("--chunk", args->chunk, "--fast: frames decoded together (1 = exact, 0 = all)")
      ->capture_default_str();
  synthesize->add_option("--seed", args->seed, "Seed of the latent samples")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  synthesize->add_option("--latent", args->latent, "posterior | prior | mean")
      ->check(CLI::IsMember({"posterior", "prior", "mean"}))
      ->capture_default_str();
  synthesize->add_option("--temperature", args->temperature, "Latent sampling temperature (finite, 0 to 100)")
      ->check(CLI::Validator(
          [](std::string& v) -> std::string {
            char* end = nullptr;
            const double t = std::strtod(v.c_str(), &end);
            if (end == v.c_str() || *end != '\0' || !std::isfinite(t) || t < 0 || t > 100)
              return "expected a finite temperature from 0 to 100, got " + v;
            return "";
          },
          "0..100"))
      ->capture_default_str();
  synthesize->add_option("--checkpoint", args->which, "best | last | a checkpoint file")
      ->capture_default_str();
  synthesize->add_option("--out", args->out, "Output directory")->required();
  synthesize->add_option("--formats", args->formats, "Comma list: npy,obj,ply,csv,wav,mp4,glb")
      ->capture_default_str();
  synthesize->callback([&ctx, args, text] {
    args->text_given = text->count() > 0;
    ctx.action = [args, &ctx] { return commands_synthesize_detail::run_synthesize(*args, ctx); };
  });
}

void add_render_command(CLI::App& app, Context& ctx) {
  auto args = std::make_shared<commands_synthesize_detail::RenderArgs>();
  CLI::App* render = app.add_subcommand(
      "render",
      "Render mesh sequences to MP4 (H.264, speech muxed in) plus a contact sheet PNG; several inputs "
      "are drawn side by side");
  render
      ->add_option("input", args->inputs,
                   "Export directories (vertices.npy+faces.npy, deltas.npy with --rig, obj/ or ply/ frames) "
                   "or Live Link Face .csv takes (expanded with --rig)")
      ->required();
  render->add_option("--out", args->out, "Output .mp4")->required();
  render->add_option("--audio", args->audio,
                     "WAV to mux (default: the first input's speech.wav / <stem>.wav)");
  render->add_option("--label", args->labels, "Panel label, one per input (default: the input's name)");
  render->add_option("--rig", args->rig, "Rig for .csv and deltas.npy inputs (procedural | DIR | manifest)");
  render->add_option("--sheet", args->sheet, "Contact sheet PNG (default: <out stem>_sheet.png)");
  render->add_option("--size", args->size, "Panel size in pixels (even)")->capture_default_str();
  render->add_option("--keyframes", args->keyframes, "Keyframes on the contact sheet")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  render->add_option("--fps", args->fps, "Frame rate of the video (inputs are resampled)")
      ->check(CLI::Range(1.0, 240.0))
      ->capture_default_str();
  render->add_flag("--no-overlay", args->no_overlay, "No labels, phone or time drawn into the video");
  render->callback(
      [&ctx, args] { ctx.action = [args] { return commands_synthesize_detail::run_render(*args); }; });
}

}  // namespace phonemenet::cli
