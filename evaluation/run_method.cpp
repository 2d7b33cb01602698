#include "evaluation/run_method.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <numeric>

#include "datasets/corpus_audio.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/stages.h"

namespace phonemenet {

namespace run_method_detail {

class RunMethod : public Method {
 public:
  RunMethod(const std::string& dir, const EvalSpace& space, const RunMethodOptions& o)
      : space_(space), options_(o), run_(load_run(dir, o.device, o.checkpoint)), tokenizer_(run_.symbols) {
    namespace fs = std::filesystem;
    fs::path p = fs::path(dir).lexically_normal();
    if (p.filename().empty()) p = p.parent_path();
    name_ = p.filename().string();
    if (name_ == "phonemenet") name_ = p.parent_path().filename().string();
    if (o.variant == RunVariant::kTeacherForced) name_ += "/teacher_forced";
    if (o.variant == RunVariant::kTrainFed) name_ += "/train_fed";
    if (o.variant == RunVariant::kReconstruction) {
      name_ += "/vq_recon";
      if (!run_.model->vqvae)
        throw ConfigError(run_.dir +
                          ": --diagnose vq_recon needs a run with the VQ prior (use_vq_prior: true)");
    }
    if (run_.vertices != space.vertices)
      throw DataError(run_.dir + ": the run predicts " + std::to_string(run_.vertices) +
                      " vertices, the corpus has " + std::to_string(space.vertices) +
                      " (another rig or mask?)");
    multi_ = run_.model->options.mode() == SubjectMode::kMulti;
    for (size_t i = 0; i < run_.subjects.size(); ++i)
      subject_ids_[run_.subjects[i]] = static_cast<int64_t>(i);
    latent_ = parse_latent_mode(o.latent);
    run_.model->eval();
  }
  const std::string& name() const override { return name_; }
  bool deterministic() const override {
    return !multi_ || latent_ == LatentMode::kMean || options_.variant != RunVariant::kGenerate;
  }
  std::string source() const override { return run_.checkpoint; }

  nlohmann::json diagnostics() const override {
    if (code_hits_.empty()) return nullptr;
    double hits = 0, total = 0;
    nlohmann::json per = nlohmann::json::object();
    for (const auto& [id, h] : code_hits_) {
      hits += h.matches, total += h.positions;
      per[id] = h.matches / h.positions;
    }
    return {{"code_accuracy", hits / total}, {"code_accuracy_per_sequence", per}};
  }

  torch::Tensor predict(const TestSequence& seq, int64_t k) override {
    torch::NoGradGuard ng;
    int64_t subject = 0;
    if (multi_) {
      auto it = subject_ids_.find(seq.subject_name);
      if (it == subject_ids_.end())
        throw DataError(run_.dir + ": subject " + quote(seq.subject_name) + " of " + seq.id +
                        " is not in the run's subject table");
      subject = it->second;
    }
    // Pieces: the corpus chunks when the durations are the alignment's, else the whole utterance.
    std::vector<std::pair<std::vector<std::string>, std::vector<int64_t>>> pieces;
    bool aligned = true;
    {
      std::vector<std::string> phones;
      std::vector<int64_t> durations;
      for (int64_t i : seq.chunks) {
        const Sample& s = space_.corpus->samples[static_cast<size_t>(i)];
        phones.insert(phones.end(), s.phones.begin(), s.phones.end());
        durations.insert(durations.end(), s.durations.begin(), s.durations.end());
      }
      aligned = phones == seq.phones && durations == seq.durations;
    }
    if (aligned) {
      for (int64_t i : seq.chunks) {
        const Sample& s = space_.corpus->samples[static_cast<size_t>(i)];
        pieces.emplace_back(s.phones, s.durations);
      }
    } else {
      if (options_.variant != RunVariant::kGenerate)
        throw ConfigError(name_ +
                          ": the teacher-forced and VQ-VAE rows need the alignment's durations "
                          "(--durations alignment)");
      pieces.emplace_back(seq.phones, seq.durations);
    }
    if (options_.variant != RunVariant::kGenerate) return predict_from_truth(seq, subject);
    const int64_t K = deterministic() ? 1 : k;
    GenerateOptions go;
    go.latent(latent_).temperature(options_.temperature).samples(K);
    const torch::Device device(options_.device);
    std::vector<torch::Tensor> parts;
    torch::Tensor gt;  // the ground truth [T, D], for the code accuracy of aligned pieces
    int64_t at = 0;
    CodeHits hits;
    for (const auto& [phones, durations] : pieces) {
      const std::vector<int64_t> ids = tokenizer_.encode(phones);
      const auto S = static_cast<int64_t>(ids.size());
      const torch::Tensor id_t = torch::tensor(ids, torch::kInt64).view({1, S}).to(device);
      const torch::Tensor len_t = torch::tensor({S}, torch::kInt64).to(device);
      const torch::Tensor dur_t = torch::tensor(durations, torch::kInt64).view({1, S}).to(device);
      const torch::Tensor subj_t = torch::tensor({subject}, torch::kInt64).to(device);
      const GenerateOutput g = run_.model->generate(id_t, len_t, dur_t, subj_t, go);
      parts.push_back(g.deltas.select(1, 0).to(torch::kCPU, torch::kFloat));  // [K, T_piece, D]
      if (aligned && g.indices.defined()) {
        const int64_t T =
            static_cast<int64_t>(std::accumulate(durations.begin(), durations.end(), int64_t{0}));
        if (!gt.defined()) gt = space_.ground_truth(seq);
        hits.add(g.indices.select(1, 0), truth_codes(gt.narrow(0, at, T)));
        at += T;
      }
    }
    if (hits.positions > 0) code_hits_.emplace(seq.id, hits);  // the first predict() of an utterance
    return torch::cat(parts, 1).contiguous();
  }

 private:
  // Teacher-forced or reconstructed deltas [1, T, D] from the ground truth, chunk by chunk.
  torch::Tensor predict_from_truth(const TestSequence& seq, int64_t subject) {
    const torch::Device device(options_.device);
    const torch::Tensor gt = space_.ground_truth(seq);  // [T, D]
    std::vector<torch::Tensor> parts;
    int64_t at = 0;
    CodeHits hits;
    for (int64_t i : seq.chunks) {
      const Sample& s = space_.corpus->samples[static_cast<size_t>(i)];
      const int64_t T = s.num_frames();
      const torch::Tensor target = gt.narrow(0, at, T).unsqueeze(0).to(device);
      at += T;
      const torch::Tensor lengths = torch::tensor({T}, torch::kInt64).to(device);
      if (options_.variant == RunVariant::kReconstruction) {
        parts.push_back(run_.model->vqvae->forward(target, lengths).recon.squeeze(0).to(torch::kCPU));
        continue;
      }
      const std::vector<int64_t> ids = tokenizer_.encode(s.phones);
      const auto S = static_cast<int64_t>(ids.size());
      CorpusBatch b;
      b.phone_ids = torch::tensor(ids, torch::kInt64).view({1, S}).to(device);
      b.phone_mask = torch::ones({1, S}, torch::TensorOptions().dtype(torch::kBool).device(device));
      b.durations = torch::tensor(s.durations, torch::kInt64).view({1, S}).to(device);
      b.frame_lengths = lengths;
      b.motion = target;
      b.frame_mask = torch::ones({1, T}, torch::TensorOptions().dtype(torch::kBool).device(device));
      b.subject = torch::tensor({subject}, torch::kInt64).to(device);
      torch::Tensor feed;  // teacher forcing: the ground truth
      if (options_.variant == RunVariant::kTrainFed) {
        const StageTrainConfig& tc = run_.config.train.stage("phonemenet");
        feed = stage2_repeatable_feed(run_.model, b, tc.feedback, tc.scheduled_sampling);
      }
      const PhonemeNetOutput out =
          run_.model->forward(b.phone_ids, torch::tensor({S}, torch::kInt64).to(device), b.durations, lengths,
                              target, b.subject, feed);
      parts.push_back(out.deltas_pred.squeeze(0).to(torch::kCPU));
      if (out.indices.defined()) hits.add(out.indices, truth_codes(target.squeeze(0)));
    }
    if (hits.positions > 0) code_hits_.emplace(seq.id, hits);
    return torch::cat(parts, 0).to(torch::kFloat).unsqueeze(0).contiguous();
  }

  /// The stage-1 codes of ground-truth deltas [T, D]: [1, T*F] int64.
  torch::Tensor truth_codes(const torch::Tensor& gt) {
    VqVae& vq = run_.model->vqvae;
    const torch::Device device(options_.device);
    const torch::Tensor x = gt.unsqueeze(0).to(device, torch::kFloat);
    const torch::Tensor len = torch::tensor({gt.size(0)}, torch::kInt64).to(device);
    return vq->quantize(vq->encode(x, len), len).indices;
  }
  /// Matching codes over one utterance's pieces.
  struct CodeHits {
    double matches = 0, positions = 0;
    /// Adds predicted codes [K or 1, N] against the truth [1, N].
    void add(const torch::Tensor& predicted, const torch::Tensor& truth) {
      const double n = static_cast<double>(predicted.numel());
      matches += code_accuracy(predicted, truth) * n;
      positions += n;
    }
  };

  const EvalSpace& space_;
  RunMethodOptions options_;
  LoadedRun run_;
  /// Utterance -> its code matches, from its first predict() (predict_condition's other subjects do
  /// not count).
  std::map<std::string, CodeHits> code_hits_;
  Tokenizer tokenizer_;
  std::string name_;
  bool multi_ = false;
  LatentMode latent_ = LatentMode::kPosterior;
  std::map<std::string, int64_t> subject_ids_;
};

std::string canonical(const std::string& p) {
  std::error_code ec;
  const auto c = std::filesystem::weakly_canonical(p, ec);
  return ec ? p : c.string();
}

/// A run of a speech-driven family (FaceFormer, CodeTalker) driven by the test utterances' speech.
class SpeechRunMethod : public Method {
 public:
  SpeechRunMethod(const std::string& dir, const EvalSpace& space, const RunMethodOptions& o)
      : space_(space), run_(load_speech_run(dir, o.device, o.checkpoint)) {
    namespace fs = std::filesystem;
    fs::path p = fs::path(dir).lexically_normal();
    if (p.filename().empty()) p = p.parent_path();
    name_ = p.filename().string();
    // DIR/faceformer given as the stage folder itself: name it after DIR.
    if (name_ == run_.family && canonical(run_.dir) == canonical(p.string()) &&
        !p.parent_path().filename().empty())
      name_ = p.parent_path().filename().string();
    std::vector<std::string> problems;
    const std::string run_root = run_.info.value("data_root", std::string());
    if (canonical(run_root) != canonical(o.data.root))
      problems.push_back("corpus " + quote(run_root) + " vs " + quote(o.data.root));
    if (run_.info.value("format", std::string()) != o.data.format)
      problems.push_back("format " + quote(run_.info.value("format", std::string())) + " vs " +
                         quote(o.data.format));
    if (run_.info.value("rig", std::string()) != o.data.rig)
      problems.push_back("rig " + quote(run_.info.value("rig", std::string())) + " vs " + quote(o.data.rig));
    if (run_.vertices != space.vertices)
      problems.push_back("vertices " + std::to_string(run_.vertices) + " vs " +
                         std::to_string(space.vertices));
    if (!problems.empty()) {
      std::string msg = run_.dir + ": this " + run_.family +
                        " run was trained on another corpus or rig than the one "
                        "evaluated (run vs evaluation config): ";
      for (size_t i = 0; i < problems.size(); ++i) msg += (i ? "; " : "") + problems[i];
      throw DataError(msg);
    }
    ChunkAudio audio = load_chunk_audio(*space.corpus, o.data, {Split::kTest}, o.data.frame_tolerance);
    audio_ = std::move(audio.samples);
    for (const auto& m : audio.missing) missing_[m.file] = m.reason;
  }
  const std::string& name() const override { return name_; }
  bool deterministic() const override { return true; }
  std::string source() const override { return run_.checkpoint; }

  std::vector<std::string> conditions() const override { return run_.subjects; }

  torch::Tensor predict(const TestSequence& seq, int64_t) override {
    return predict_condition(seq, seq.subject_name).unsqueeze(0);
  }

  torch::Tensor predict_condition(const TestSequence& seq, const std::string& condition) override {
    std::vector<torch::Tensor> parts;
    for (int64_t i : seq.chunks) {
      const torch::Tensor& a = audio_.at(static_cast<size_t>(i));
      if (!a.defined())
        throw DataError(run_.dir + ": test utterance " + seq.id + " has no audio (" + missing_reason(seq.id) +
                        "); audio-driven baselines need the speech of every test utterance");
      parts.push_back(a);
    }
    auto it = std::find(run_.subjects.begin(), run_.subjects.end(), condition);
    if (it == run_.subjects.end())
      throw DataError(run_.dir + ": subject " + quote(condition) + " of " + seq.id +
                      " is not in the run's subject table");
    const int64_t subject = it - run_.subjects.begin();
    return run_.predict(torch::cat(parts), seq.frames, subject);
  }

 private:
  std::string missing_reason(const std::string& id) const {
    for (const auto& [file, reason] : missing_)
      if (file.find(id) != std::string::npos || reason.find(id) != std::string::npos) return reason;
    return "no audio file";
  }
  const EvalSpace& space_;
  LoadedSpeechRun run_;
  std::string name_;
  std::vector<torch::Tensor> audio_;
  std::map<std::string, std::string> missing_;
};

bool speech_driven(const std::string& dir) {
  const ModelFamily* f = family_of_run(dir);
  return f && f->input == FamilyInput::kSpeech;
}

}  // namespace run_method_detail

std::unique_ptr<Method> make_run_method(const std::string& dir, const EvalSpace& space,
                                        const RunMethodOptions& options) {
  if (run_method_detail::speech_driven(dir)) {
    if (options.variant != RunVariant::kGenerate)
      throw ConfigError(dir + ": the teacher-forced and VQ-VAE rows are for PhonemeNet runs only");
    return std::make_unique<run_method_detail::SpeechRunMethod>(dir, space, options);
  }
  return std::make_unique<run_method_detail::RunMethod>(dir, space, options);
}

std::vector<std::unique_ptr<Method>> make_run_methods(const std::string& dir, const EvalSpace& space,
                                                      RunMethodOptions options, bool diagnose) {
  std::vector<std::unique_ptr<Method>> rows;
  options.variant = RunVariant::kGenerate;
  rows.push_back(make_run_method(dir, space, options));
  if (diagnose && !run_method_detail::speech_driven(dir)) {
    for (RunVariant v : {RunVariant::kTeacherForced, RunVariant::kTrainFed, RunVariant::kReconstruction}) {
      options.variant = v;
      rows.push_back(make_run_method(dir, space, options));
    }
  }
  return rows;
}

}  // namespace phonemenet
