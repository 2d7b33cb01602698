// Figures 7 and 8 of the paper for an experiment's runs (experiment_figures.h).
#include "evaluation/experiment_figures.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <memory>

#include "datasets/corpus_audio.h"
#include "datasets/rig.h"
#include "evaluation/methods.h"
#include "evaluation/run_method.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/image.h"
#include "phonemenet/export/render.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/phones.h"

namespace phonemenet {

namespace experiment_figures_detail {

namespace fs = std::filesystem;

/// Index of the first span of `phone` in the alignment, or -1.
int64_t first_span(const TestSequence& seq, const std::string& phone) {
  for (size_t i = 0; i < seq.aligned_phones.size(); ++i)
    if (strip_stress(seq.aligned_phones[i]) == phone) return static_cast<int64_t>(i);
  return -1;
}

/// The middle frame of span `i`.
int64_t span_middle(const TestSequence& seq, int64_t i) {
  int64_t start = 0;
  for (int64_t j = 0; j < i; ++j) start += seq.aligned_durations[static_cast<size_t>(j)];
  return start + seq.aligned_durations[static_cast<size_t>(i)] / 2;
}

std::vector<PhoneSpan> phone_spans(const TestSequence& seq, double fps) {
  std::vector<PhoneSpan> spans;
  int64_t f = 0;
  for (size_t i = 0; i < seq.aligned_phones.size(); ++i) {
    const int64_t d = seq.aligned_durations[i];
    spans.push_back({seq.aligned_phones[i], static_cast<double>(f) / fps, static_cast<double>(f + d) / fps});
    f += d;
  }
  return spans;
}

/// A label at (x, y) that fits `width` pixels: scale 2, else scale 1, else cut with "..".
void draw_label(Image& image, int x, int y, const std::string& text, int width) {
  int scale = text_width(text, 2) <= width ? 2 : 1;
  std::string t = text;
  while (t.size() > 3 && text_width(t, scale) > width) t = t.substr(0, t.size() - 3) + "..";
  draw_text(image, x, y + (scale == 1 ? 4 : 0), t, scale, 20, 20, 20);
}

/// A column of the figures: its label and its deltas [T, D] per drawn sequence.
struct Column {
  std::string label;
  std::map<std::string, torch::Tensor> deltas;  ///< by sequence id
};

/// Full meshes [T, Vf, 3]: the subject's template plus the deltas on the space's vertices.
torch::Tensor full_meshes(const EvalSpace& space, const TestSequence& seq, const torch::Tensor& deltas) {
  const torch::Tensor tpl = space.templates[static_cast<size_t>(seq.subject)];
  const int64_t T = deltas.size(0);
  torch::Tensor full = tpl.unsqueeze(0).repeat({T, 1, 1}).contiguous();
  full.index_add_(1, space.vertex_map, deltas.reshape({T, space.vertices, 3}).to(torch::kFloat32));
  return full;
}

}  // namespace experiment_figures_detail

ComparisonFigures render_comparison_figures(const ExperimentConfig& config,
                                            const ComparisonFigureOptions& o) {
  using namespace experiment_figures_detail;
  ComparisonFigures result;
  if (o.out.empty()) throw ConfigError("figures: no output folder");
  if (o.panel < 64 || o.panel % 2 != 0)
    throw ConfigError("figures: panel size must be even and >= 64, got " + std::to_string(o.panel));
  check_osmesa_available();
  if (o.video) find_ffmpeg();
  fs::create_directories(o.out);
  const TestData data = load_test_data(config.data, config.run.dir);
  const std::shared_ptr<const PreparedCorpus>& corpus = data.corpus;
  const EvalSpace& space = data.space;
  const std::vector<TestSequence>& seqs = data.seqs;
  const std::shared_ptr<const BlendshapeRig>& rig = space.rig;

  // The sentence: spoken by two subjects and containing the phone, else any with the phone.
  const TestSequence* a = nullptr;
  const TestSequence* b = nullptr;
  for (const auto& s : seqs) {
    if (first_span(s, o.phone) < 0) continue;
    for (const auto& t : seqs)
      if (&t != &s && t.text == s.text && t.subject != s.subject && first_span(t, o.phone) >= 0) {
        a = &s;
        b = &t;
        break;
      }
    if (a != nullptr) break;
  }
  if (a == nullptr) {
    for (const auto& s : seqs)
      if (first_span(s, o.phone) >= 0) {
        a = &s;
        break;
      }
    result.warnings.push_back("Figure 8 skipped: no test sentence with " + o.phone +
                              " is spoken by two subjects");
  }
  if (a == nullptr) {
    a = &seqs.front();
    result.warnings.push_back("no test utterance contains " + o.phone + "; Figure 7 uses " + a->id);
  }
  result.utterance = a->id;
  std::vector<const TestSequence*> drawn = {a};
  if (b != nullptr) drawn.push_back(b);

  // The columns: GT, then the methods, sample 0 on the alignment (as `evaluate`).
  std::vector<Column> columns;
  Column gt;
  gt.label = "GT";
  for (const TestSequence* s : drawn) gt.deltas[s->id] = space.ground_truth(*s);
  columns.push_back(gt);
  std::vector<std::unique_ptr<Method>> methods;
  if (o.phoneme_mean) methods.push_back(make_phoneme_mean_method(space));
  for (const auto& dir : o.runs) {
    RunMethodOptions r;
    r.device = config.run.device;
    r.data = config.data;
    for (auto& m : make_run_methods(dir, space, r, false)) methods.push_back(std::move(m));
  }
  for (auto& m : methods) {
    Column c;
    c.label = m->name();
    for (const TestSequence* s : drawn) {
      torch::NoGradGuard ng;
      torch::Tensor p = m->predict(*s, 1);
      if (p.dim() == 3) p = p[0];
      if (!torch::isfinite(p).all().item<bool>())
        throw DataError("figures: method " + quote(m->name()) + " predicted non-finite values for " + s->id);
      c.deltas[s->id] = p.to(torch::kFloat32).contiguous();
    }
    columns.push_back(std::move(c));
  }

  RenderOptions ro;
  ro.width = ro.height = o.panel;
  ro.fps = corpus->fps;
  const torch::Tensor framing =
      space.templates[static_cast<size_t>(a->subject)].index_select(0, space.vertex_map);
  // Figure 7: every column on the sentence, with its speech.
  {
    std::vector<RenderTrack> tracks;
    for (const auto& c : columns) {
      const torch::Tensor d = c.deltas.at(a->id);
      const int64_t T = std::min<int64_t>(d.size(0), a->frames);
      tracks.push_back({full_meshes(space, *a, d.narrow(0, 0, T)), rig->faces(), framing, c.label});
    }
    const std::vector<PhoneSpan> spans = phone_spans(*a, corpus->fps);
    const std::string stem = (fs::path(o.out) / ("fig7_" + a->file_stem)).string();
    write_png(stem + "_sheet.png", render_contact_sheet(tracks, spans, 8, ro));
    result.files.push_back(stem + "_sheet.png");
    if (o.video) {
      std::string wav;
      const ChunkAudio audio =
          load_chunk_audio(*corpus, config.data, {Split::kTest}, config.data.frame_tolerance);
      std::vector<torch::Tensor> pieces;
      for (int64_t c : a->chunks)
        if (audio.samples[static_cast<size_t>(c)].defined())
          pieces.push_back(audio.samples[static_cast<size_t>(c)]);
      if (pieces.size() == a->chunks.size() && !pieces.empty()) {
        wav = stem + ".speech.wav";
        write_wav(wav, Audio{torch::cat(pieces).unsqueeze(0), audio.sample_rate});
      } else {
        result.warnings.push_back("Figure 7 has no sound: " + a->id + " has no audio file");
      }
      const std::string partial = stem + ".partial.mp4";
      render_video(tracks, partial, wav, spans, ro);
      fs::rename(partial, stem + ".mp4");
      if (!wav.empty()) fs::remove(wav);
      result.files.push_back(stem + ".mp4");
    }
  }
  // Figure 8: two subjects × columns at the middle of the phone, framed on the lips.
  if (b != nullptr) {
    const std::vector<int64_t>& lips = space.regions.lips;
    torch::Tensor mouth = framing;
    if (!lips.empty()) {  // the lips' box, widened 2.5x about its centre: mouth, chin and cheeks
      const torch::Tensor p = framing.index_select(0, torch::tensor(lips, torch::kInt64));
      const torch::Tensor c = p.mean(0, true);
      mouth = c + 2.5 * (p - c);
    }
    MeshRenderer renderer(rig->faces(), mouth, o.panel, o.panel);
    const int label_w = 8 * 14, head_h = 28, scale = 2;
    Image sheet(label_w + o.panel * static_cast<int>(columns.size()), head_h + o.panel * 2, 255, 255, 255);
    for (size_t c = 0; c < columns.size(); ++c)
      draw_label(sheet, label_w + o.panel * static_cast<int>(c) + 4, 8, columns[c].label, o.panel - 8);
    int row = 0;
    for (const TestSequence* s : drawn) {
      const int64_t frame = span_middle(*s, first_span(*s, o.phone));
      draw_text(sheet, 4, head_h + o.panel * row + o.panel / 2, s->subject_name, scale, 20, 20, 20);
      for (size_t c = 0; c < columns.size(); ++c) {
        const torch::Tensor d = columns[c].deltas.at(s->id);
        const int64_t f = std::min<int64_t>(frame, d.size(0) - 1);
        const torch::Tensor mesh = full_meshes(space, *s, d.narrow(0, f, 1))[0];
        blit(sheet, renderer.render(mesh), label_w + o.panel * static_cast<int>(c), head_h + o.panel * row);
      }
      ++row;
    }
    draw_text(sheet, 4, 8, o.phone, scale, 160, 30, 30);
    const std::string path = (fs::path(o.out) / ("fig8_" + o.phone + ".png")).string();
    write_png(path, sheet);
    result.files.push_back(path);
  }
  return result;
}

}  // namespace phonemenet
