// OUT/view/ of an evaluation (evaluator_internal.h write_view): the first test utterance as GT and
// every method made it, for `phonemenet view EVAL_DIR`.
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "evaluation/evaluator_internal.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/export/arkit_solve.h"
#include "phonemenet/export/exporters.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/speech.h"

namespace phonemenet {

namespace evaluator_detail {

std::string write_view(const std::string& dir, const EvalSpace& space, const ViewTake& v, int fps) {
  namespace fs = std::filesystem;
  if (!v.active) return "";
  if (!space.rig || !space.rig->faces().defined() || space.rig->faces().numel() == 0)
    return "view/ skipped: the rig has no faces to draw";
  const auto& present = space.rig->present();
  if (std::none_of(present.begin(), present.end(), [](bool b) { return b; }))
    return "view/ skipped: rig " + quote(space.rig->name()) + " has no ARKit shapes to drive a .glb with";
  if (v.gt.size(1) != space.rig->basis().size(1))
    return "view/ skipped: the deltas (" + std::to_string(v.gt.size(1) / 3) +
           " vertices) are not the rig's " + std::to_string(space.rig->basis().size(1) / 3) +
           " masked vertices";
  const std::string partial = dir + ".partial";
  fs::remove_all(partial);
  fs::create_directories(partial);
  const ArkitSolver solver(*space.rig, ExportOptions().solve);
  write_glb(partial + "/rig.glb", *space.rig, torch::zeros({1, 52}), GlbOptions{static_cast<double>(fps)});
  nlohmann::json panels = nlohmann::json::array();
  auto add = [&](const std::string& name, const torch::Tensor& deltas, nlohmann::json metrics, bool gt) {
    const ArkitSolveResult r = solver.solve(deltas);
    const torch::Tensor w = r.weights.contiguous();
    nlohmann::json rows = nlohmann::json::array();
    const float* x = w.data_ptr<float>();
    for (int64_t t = 0; t < w.size(0); ++t) {
      nlohmann::json row = nlohmann::json::array();
      for (int64_t k = 0; k < 52; ++k) row.push_back(std::round(1e5 * x[t * 52 + k]) / 1e5);
      rows.push_back(row);
    }
    const std::string file = std::to_string(panels.size()) + ".json";
    write_file_bytes(partial + "/" + file, rows.dump() + "\n");
    metrics["ARKit residual"] = r.rms_error;
    panels.push_back({{"name", name},
                      {"weights", file},
                      {"frames", w.size(0)},
                      {"ground_truth", gt},
                      {"subject", v.seq.subject_name},
                      {"metrics", metrics}});
  };
  add("GT", v.gt, nlohmann::json::object(), true);
  for (size_t i = 0; i < v.preds.size(); ++i) add(v.preds[i].first, v.preds[i].second, v.metrics[i], false);
  // The utterance's timing (the corpus alignment the methods were driven by), with its words where
  // flite's G2P of the transcript has the same phones.
  const std::vector<std::string>& ph = v.seq.aligned_phones.empty() ? v.seq.phones : v.seq.aligned_phones;
  const std::vector<int64_t>& du = v.seq.aligned_phones.empty() ? v.seq.durations : v.seq.aligned_durations;
  G2pResult timing;
  timing.fps = fps;
  int64_t f = 0;
  for (size_t k = 0; k < ph.size(); ++k) {
    G2pPhone p;
    p.phone = ph[k];
    p.start = static_cast<double>(f) / fps;
    f += du[k];
    p.end = static_cast<double>(f) / fps;
    timing.phones.push_back(p);
    timing.frames.push_back(du[k]);
  }
  timing.total_seconds = static_cast<double>(f) / fps;
  try {
    G2pOptions go;
    go.fps = fps;
    const G2pResult said = text_to_phones(v.seq.text, go);
    std::vector<size_t> spoken;  // indices of non-silence phones
    for (size_t k = 0; k < timing.phones.size(); ++k)
      if (!is_silence_label(timing.phones[k].phone) && timing.phones[k].phone != "sil") spoken.push_back(k);
    size_t n = 0;
    bool same = true;
    std::vector<G2pWord> words;
    for (const G2pWord& w : said.words) {
      if (n + static_cast<size_t>(w.num_phones) > spoken.size()) {
        same = false;
        break;
      }
      G2pWord out = w;
      out.first_phone = static_cast<int>(spoken[n]);
      out.start = timing.phones[spoken[n]].start;
      out.end = timing.phones[spoken[n + static_cast<size_t>(w.num_phones) - 1]].end;
      for (int j = 0; j < w.num_phones; ++j)
        timing.phones[spoken[n + static_cast<size_t>(j)]].word = static_cast<int>(words.size());
      words.push_back(out);
      n += static_cast<size_t>(w.num_phones);
    }
    if (same && n == spoken.size())
      timing.words = words;
    else
      for (auto& p : timing.phones) p.word = -1;
  } catch (const Error&) {
    for (auto& p : timing.phones) p.word = -1;
  }
  write_textgrid(partial + "/phones.TextGrid", timing_textgrid(timing));
  try {
    write_wav(partial + "/speech.wav", synthesize_speech(timing));
  } catch (const Error&) {
    // no speech for this timing (flite): the page plays without sound
  }
  const nlohmann::json vj = {{"title", v.seq.id + ": " + quote(v.seq.text, 80)},
                             {"utterance", v.seq.id},
                             {"text", v.seq.text},
                             {"fps", fps},
                             {"rig", "rig.glb"},
                             {"weights_from", "the rig's ARKit solve of each method's vertex deltas"},
                             {"panels", panels}};
  write_file_bytes(partial + "/view.json", vj.dump(2) + "\n");
  fs::remove_all(dir);
  fs::rename(partial, dir);
  return "";
}

}  // namespace evaluator_detail

}  // namespace phonemenet
