#include "phonemenet/infer/synthesize.h"

#include <torch/nn/utils.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <numeric>
#include <optional>

#include "datasets/corpus.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/tokenizer.h"

namespace phonemenet {

namespace synthesize_detail {

torch::Device model_device(const LoadedRun& run) {
  for (const auto& p : run.model->parameters()) return p.device();
  return torch::kCPU;
}

int64_t subject_index(const LoadedRun& run, const std::string& name) {
  if (run.subjects.empty()) return 0;
  if (name.empty()) return 0;
  for (size_t i = 0; i < run.subjects.size(); ++i)
    if (run.subjects[i] == name) return static_cast<int64_t>(i);
  throw DataError("unknown subject " + quote(name) + "; the run knows " + subject_list(run));
}

// The mesh a run trained on a vocaset corpus animates for one subject: that subject's template
// (DIR/templates/<subject>.obj|ply|off|npy, every vertex animated, no blendshapes), read again from the
// corpus the run names, since its deltas are offsets from it.
BlendshapeRig subject_template_rig(const LoadedRun& run, int64_t subject) {
  const std::string root = run.info.value("data_root", std::string());
  const std::string name = run.subjects.empty() ? "" : run.subjects.at(static_cast<size_t>(subject));
  const std::string file = vocaset_template_file(root, name);
  if (file.empty())
    throw DataError(run.dir + ": the run was trained on the vocaset corpus " + quote(root) +
                    "; exporting subject " + quote(name) + " needs its template " +
                    (std::filesystem::path(root) / "templates" / (name + ".obj")).string() +
                    " (or .ply/.off/.npy), which is not there");
  torch::Tensor vertices, faces;
  if (std::filesystem::path(file).extension() == ".npy") {
    vertices = read_npy(file).to(torch::kFloat32).reshape({-1, 3});
  } else {
    const Mesh m = read_mesh(file);
    vertices = m.vertices.to(torch::kFloat32);
    if (m.faces.size(0) > 0) faces = m.faces;
  }
  if (vertices.size(0) != run.vertices)
    throw DataError(file + ": the template has " + std::to_string(vertices.size(0)) + " vertices, the run " +
                    std::to_string(run.vertices));
  const int64_t v = vertices.size(0);
  return BlendshapeRig::from_parts(
      "vocaset:" + name, vertices.contiguous(), faces, torch::arange(v, torch::kInt64),
      torch::zeros({static_cast<int64_t>(kArkitCount), v * 3}), std::vector<bool>(kArkitCount, false), {});
}

// Phone indices where a piece may start: the first phone of a word or a pause.
std::vector<int64_t> piece_starts(const G2pResult& t) {
  std::vector<int64_t> starts;
  for (size_t i = 1; i < t.phones.size(); ++i) {
    const bool pause = t.phones[i].word < 0;
    const bool word_start = !pause && t.phones[i].word != t.phones[i - 1].word;
    if (pause || word_start) starts.push_back(static_cast<int64_t>(i));
  }
  return starts;
}

}  // namespace synthesize_detail

std::string subject_list(const LoadedRun& run) {
  if (run.subjects.empty()) return "(none: single-subject run)";
  return join(run.subjects, ", ");
}

torch::Tensor generate_timing(const LoadedRun& run, const std::vector<std::string>& phones,
                              const std::vector<int64_t>& frames, int64_t subject,
                              const SynthesisOptions& options) {
  TORCH_CHECK(phones.size() == frames.size() && !phones.empty(), "generate_timing: ", phones.size(),
              " phones for ", frames.size(), " durations");
  const torch::Device device = synthesize_detail::model_device(run);
  const Tokenizer tokenizer(run.symbols);
  const std::vector<int64_t> ids = tokenizer.encode(phones);
  const auto S = static_cast<int64_t>(ids.size());
  torch::Tensor id_t = torch::tensor(ids, torch::kLong).view({1, S}).to(device);
  torch::Tensor dur_t = torch::tensor(frames, torch::kLong).view({1, S}).to(device);
  torch::Tensor len_t = torch::full({1}, S, torch::kLong).to(device);
  torch::Tensor subj_t = torch::full({1}, subject, torch::kLong).to(device);
  torch::manual_seed(options.seed());
  torch::NoGradGuard no_grad;    // not InferenceMode: callers modify the returned tensors in place
  PhonemeNet model = run.model;  // shares the module; generate() is not const
  model->eval();
  GenerateOutput g = model->generate(id_t, len_t, dur_t, subj_t,
                                     GenerateOptions()
                                         .latent(options.latent())
                                         .temperature(options.temperature())
                                         .samples(options.samples())
                                         .mode(options.mode())
                                         .fast_sweeps(options.fast_sweeps())
                                         .fast_chunk(options.fast_chunk())
                                         .on_frame(options.on_frame()));
  return g.deltas.select(1, 0).to(torch::kCPU, torch::kFloat).contiguous();
}

SynthesisResult synthesize_text(const LoadedRun& run, const std::string& text,
                                const SynthesisOptions& options) {
  if (options.samples() < 1)
    throw DataError("samples must be >= 1, got " + std::to_string(options.samples()));
  if (options.overlap_words() < 0) throw DataError("overlap_words must be >= 0");
  int64_t characters = 0;  // UTF-8 code points, not bytes
  for (unsigned char c : text) characters += (c & 0xC0) != 0x80 ? 1 : 0;
  if (options.max_characters() > 0 && characters > options.max_characters())
    throw DataError("the text has " + std::to_string(characters) + " characters, more than the " +
                    std::to_string(options.max_characters()) +
                    " of one utterance (about 2 minutes of speech); split it into sentences, one per line, "
                    "and give them with --text-file");
  SynthesisResult r;
  r.subject = synthesize_detail::subject_index(run, options.subject());
  G2pOptions g2p;
  g2p.fps = run.fps;
  g2p.speaking_rate = options.speaking_rate();
  r.timing = text_to_phones(text, g2p);
  const std::vector<std::string> phones = r.timing.phone_symbols();
  const std::vector<int64_t>& frames = r.timing.frames;
  const int64_t T = std::accumulate(frames.begin(), frames.end(), int64_t{0});
  if (T < 1) throw DataError("text " + quote(text) + " gives no frames");
  if (options.on_timing()) options.on_timing()(r.timing);
  const int64_t max_frames = options.max_frames() > 0 ? options.max_frames() : run.config.data.max_frames;
  const auto t0 = std::chrono::steady_clock::now();

  std::vector<int64_t> cum(frames.size() + 1, 0);  // cum[i] = first frame of phone i
  for (size_t i = 0; i < frames.size(); ++i) cum[i + 1] = cum[i] + frames[i];
  const auto P = static_cast<int64_t>(phones.size());
  const bool streamable = options.on_frame() && options.mode() == GenerateMode::kExact &&
                          options.samples() == 1 && run.model->options.vqvae.causal() && run.model->vqvae;
  if (T <= max_frames) {
    SynthesisOptions o = options;
    if (!streamable) o.on_frame(nullptr);
    r.streamed = streamable;
    r.deltas = generate_timing(run, phones, frames, r.subject, o);
  } else {
    const std::vector<int64_t> starts = synthesize_detail::piece_starts(r.timing);
    SynthesisOptions plain = options;  // pieces are cross-faded afterwards: nothing is final while made
    plain.on_frame(nullptr);
    torch::Tensor out;
    int64_t begin = 0;  // first phone this piece owns
    int64_t pieces = 0;
    while (begin < P) {
      // Left context: `overlap_words` piece starts before `begin` (none for the first piece).
      int64_t ctx = begin;
      if (begin > 0) {
        auto it = std::lower_bound(starts.begin(), starts.end(), begin);
        const int64_t back = std::min<int64_t>(options.overlap_words(), it - starts.begin());
        ctx = back > 0 ? *(it - back) : 0;
        while (ctx < begin && cum[begin] - cum[ctx] > max_frames / 2) ++ctx;  // context ≤ half a window
      }
      // The farthest end (a piece start or the end) that fits the window.
      int64_t end = begin + 1;
      for (int64_t s : starts)
        if (s > begin && cum[s] - cum[ctx] <= max_frames) end = s;
      if (cum[P] - cum[ctx] <= max_frames) end = P;
      if (cum[end] - cum[ctx] > max_frames) {
        throw DataError("phone " + quote(phones[static_cast<size_t>(begin)]) + " at " +
                        std::to_string(cum[begin]) + " frames cannot fit a window of " +
                        std::to_string(max_frames) + " frames");
      }
      const std::vector<std::string> ph(phones.begin() + ctx, phones.begin() + end);
      const std::vector<int64_t> fr(frames.begin() + ctx, frames.begin() + end);
      torch::Tensor piece = generate_timing(run, ph, fr, r.subject, plain);  // [K, F, D]
      if (!out.defined()) {
        out = torch::zeros({piece.size(0), T, piece.size(2)}, torch::kFloat);
      }
      const int64_t overlap = cum[begin] - cum[ctx];
      if (overlap > 0) {
        torch::Tensor w = torch::arange(1, overlap + 1, torch::kFloat).div_(static_cast<double>(overlap + 1));
        w = w.view({1, overlap, 1});
        torch::Tensor prev = out.narrow(1, cum[ctx], overlap);
        prev.copy_(prev * (1 - w) + piece.narrow(1, 0, overlap) * w);
      }
      out.narrow(1, cum[begin], cum[end] - cum[begin]).copy_(piece.narrow(1, overlap, cum[end] - cum[begin]));
      begin = end;
      ++pieces;
    }
    r.deltas = out;
    r.pieces = pieces;
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

nlohmann::json synthesize_texts_to_dir(const LoadedRun& run, const std::vector<std::string>& texts,
                                       const SynthesisOptions& options, ExportOptions export_options,
                                       StagedDir& out) {
  namespace fs = std::filesystem;
  if (!run.rig) throw DataError(run.dir + ": the run has no rig to export onto");
  export_options.fps = run.fps;
  nlohmann::json items = nlohmann::json::array();
  double total_seconds = 0, total_compute = 0;
  int64_t total_frames = 0, subject_row = 0;
  for (size_t u = 0; u < texts.size(); ++u) {
    SynthesisResult r = synthesize_text(run, texts[u], options);
    total_compute += r.seconds;
    subject_row = r.subject;
    // A vocaset run animates the subject's own template; every other run its rig.
    std::optional<BlendshapeRig> template_rig;
    if (run.info.value("format", std::string()) == "vocaset")
      template_rig = synthesize_detail::subject_template_rig(run, r.subject);
    const BlendshapeRig& rig = template_rig ? *template_rig : *run.rig;
    for (int64_t k = 0; k < r.deltas.size(0); ++k) {
      std::string dir = out.path();
      if (texts.size() > 1) dir = (fs::path(dir) / ("utt" + std::to_string(u + 1))).string();
      if (r.deltas.size(0) > 1) dir = (fs::path(dir) / ("sample" + std::to_string(k))).string();
      AnimationExport anim;
      anim.deltas = r.deltas[k];
      anim.timing = r.timing;
      anim.label = run.subjects.empty() ? "PhonemeNet" : run.subjects[static_cast<size_t>(r.subject)];
      ExportReport rep = export_animation(dir, rig, anim, export_options);
      for (auto& f : rep.files) f = out.final_path(f);
      nlohmann::json item = {{"text", texts[u]},   {"sample", k},          {"dir", out.final_path(dir)},
                             {"files", rep.files}, {"frames", rep.frames}, {"seconds", rep.seconds}};
      if (rep.solved) item["arkit_residual_rms"] = rep.solve.rms_error;
      items.push_back(item);
    }
    total_frames += r.deltas.size(1);
    total_seconds += static_cast<double>(r.deltas.size(1)) / run.fps;
  }
  out.commit();
  return {{"run", run.dir},
          {"subject", run.subjects.empty() ? "" : run.subjects[static_cast<size_t>(subject_row)]},
          {"samples", options.samples()},
          {"mode", options.mode() == GenerateMode::kFast ? "fast" : "exact"},
          {"utterances", items},
          {"frames", total_frames},
          {"seconds", total_seconds},
          {"compute_seconds", total_compute},
          {"real_time_factor", total_seconds > 0 ? total_compute / total_seconds : 0.0}};
}

nlohmann::json synthesize_audio_to_dir(const LoadedSpeechRun& run, const std::string& audio, int64_t subject,
                                       ExportOptions export_options, StagedDir& out) {
  // The exporters synthesise speech from a phone timing; here the speech is the input recording,
  // written as speech.wav instead.
  auto& formats = export_options.formats;
  const auto wav_it = std::find(formats.begin(), formats.end(), "wav");
  const bool want_wav = wav_it != formats.end();
  if (want_wav) formats.erase(wav_it);
  const SpeechAudio speech = load_speech(audio, kSpeechSampleRate, true);
  const auto frames = std::max<int64_t>(1, std::llround(speech.seconds() * run.fps));
  const auto t0 = std::chrono::steady_clock::now();
  const torch::Tensor deltas = run.predict(speech.samples, frames, subject);
  const double compute = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  export_options.fps = run.fps;
  AnimationExport anim;
  anim.deltas = deltas;
  anim.label = run.family + (run.subjects.empty() ? "" : " " + run.subjects[static_cast<size_t>(subject)]);
  ExportReport rep = export_animation(out.path(), *run.rig, anim, export_options);
  if (want_wav) {
    const SpeechAudio raw = load_speech(audio, kSpeechSampleRate, false);  // the speech as heard
    Audio out_audio;
    out_audio.samples = raw.samples.unsqueeze(0);
    out_audio.sample_rate = kSpeechSampleRate;
    const std::string wav = (std::filesystem::path(out.path()) / "speech.wav").string();
    write_wav(wav, out_audio);
    rep.files.push_back(wav);
  }
  out.commit();
  for (auto& f : rep.files) f = out.final_path(f);
  const double seconds = static_cast<double>(frames) / run.fps;
  nlohmann::json j = {{"run", run.dir},
                      {"family", run.family},
                      {"audio", audio},
                      {"audio_conversion", speech.describe()},
                      {"subject", run.subjects.empty() ? "" : run.subjects[static_cast<size_t>(subject)]},
                      {"dir", out.final_path(out.path())},
                      {"files", rep.files},
                      {"frames", frames},
                      {"seconds", seconds},
                      {"compute_seconds", compute},
                      {"real_time_factor", seconds > 0 ? compute / seconds : 0.0}};
  if (rep.solved) j["arkit_residual_rms"] = rep.solve.rms_error;
  return j;
}

std::vector<SynthesizedPanel> synthesize_panels(const LoadedRun& run, const std::string& text,
                                                std::vector<std::string> subjects, uint64_t seed,
                                                const std::string& dir) {
  if (subjects.empty()) subjects.push_back(run.subjects.empty() ? "" : run.subjects.front());
  std::vector<SynthesizedPanel> out;
  for (const std::string& subject : subjects) {
    const std::string folder =
        (std::filesystem::path(dir) / (subject.empty() ? "PhonemeNet" : subject)).string();
    ExportOptions eo;
    eo.formats = {"glb", "wav"};
    SynthesisOptions so;
    so.subject(subject).seed(seed);
    StagedDir staged(folder);
    synthesize_texts_to_dir(run, {text}, so, eo, staged);  // commits the folder
    out.push_back({folder, subject});
  }
  return out;
}

}  // namespace phonemenet
