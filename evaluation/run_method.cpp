#include "evaluation/run_method.h"

#include <torch/torch.h>

#include <filesystem>
#include <map>

#include "phonemenet/core/errors.h"
#include "phonemenet/train/run_loader.h"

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
  bool deterministic() const override { return !multi_ || latent_ == LatentMode::kMean; }
  std::string source() const override { return run_.checkpoint; }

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
      pieces.emplace_back(seq.phones, seq.durations);
    }
    const int64_t K = deterministic() ? 1 : k;
    GenerateOptions go;
    go.latent(latent_).temperature(options_.temperature).samples(K);
    const torch::Device device(options_.device);
    std::vector<torch::Tensor> parts;
    for (const auto& [phones, durations] : pieces) {
      const std::vector<int64_t> ids = tokenizer_.encode(phones);
      const auto S = static_cast<int64_t>(ids.size());
      const torch::Tensor id_t = torch::tensor(ids, torch::kInt64).view({1, S}).to(device);
      const torch::Tensor len_t = torch::tensor({S}, torch::kInt64).to(device);
      const torch::Tensor dur_t = torch::tensor(durations, torch::kInt64).view({1, S}).to(device);
      const torch::Tensor subj_t = torch::tensor({subject}, torch::kInt64).to(device);
      const GenerateOutput g = run_.model->generate(id_t, len_t, dur_t, subj_t, go);
      parts.push_back(g.deltas.select(1, 0).to(torch::kCPU, torch::kFloat));  // [K, T_piece, D]
    }
    return torch::cat(parts, 1).contiguous();
  }

 private:
  const EvalSpace& space_;
  RunMethodOptions options_;
  LoadedRun run_;
  Tokenizer tokenizer_;
  std::string name_;
  bool multi_ = false;
  LatentMode latent_ = LatentMode::kPosterior;
  std::map<std::string, int64_t> subject_ids_;
};

}  // namespace run_method_detail

std::unique_ptr<Method> make_run_method(const std::string& dir, const EvalSpace& space,
                                        const RunMethodOptions& options) {
  return std::make_unique<run_method_detail::RunMethod>(dir, space, options);
}

}  // namespace phonemenet
