// `phonemenet synthesize` (text -> animation with a trained run) and `phonemenet render` (mesh
// sequences or corpus takes -> MP4 + contact sheet; export/render.h).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <iostream>
#include <memory>

#include "datasets/rig.h"
#include "phonemenet/cli/cli.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/exporters.h"
#include "phonemenet/export/image.h"
#include "phonemenet/export/render.h"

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

}  // namespace commands_synthesize_detail

void add_synthesize_command(CLI::App& app, Context& ctx) {
  CLI::App* synthesize = app.add_subcommand("synthesize", "Text to facial animation with a trained run");
  synthesize->add_option("--run", "Run directory")->required();
  synthesize->add_option("--text", "Text to animate")->required();
  synthesize->add_option("--subject", "Subject id (multi-subject models)");
  synthesize->add_option("--samples", "Number of stochastic samples (K)");
  synthesize->add_option("--out", "Output directory")->required();
  synthesize->add_option("--formats", "Comma list: npy,obj,ply,csv,wav,mp4,glb");
  synthesize->callback([&ctx] { ctx.action = not_implemented("synthesize"); });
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
