#include "train_fixtures.h"

#include <cmath>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"

namespace phonemenet::test {

std::shared_ptr<const PreparedCorpus> tiny_delta_corpus(int n_train, int n_val, uint64_t seed) {
  auto c = std::make_shared<PreparedCorpus>();
  c->format = "meshes";
  c->motion_kind = "deltas";
  c->subjects = {"s0", "s1"};
  SplitMix64 rng(seed);
  for (int i = 0; i < n_train + n_val; ++i) {
    Sample s;
    s.subject = i % 2;
    s.utterance = "s" + std::to_string(i % 2) + "/u" + std::to_string(i);
    const int64_t t = 3 + static_cast<int64_t>(rng.below(6));
    const double phase = rng.uniform(0, 3.14), freq = rng.uniform(0.3, 1.0);
    auto d = torch::zeros({t, 6});
    for (int64_t f = 0; f < t; ++f)
      for (int64_t k = 0; k < 6; ++k) d[f][k] = std::sin(phase + freq * f + 0.5 * k);
    s.deltas = d;
    s.phones = {"AH0", "B"};
    s.durations = {t / 2, t - t / 2};
    s.text = "sentence " + std::to_string(i);
    c->samples.push_back(s);
    c->splits.push_back(i < n_train ? Split::kTrain : Split::kVal);
    c->source_frames += t;
  }
  c->utterances = n_train + n_val;
  return c;
}

CorpusDataset tiny_dataset(const std::shared_ptr<const PreparedCorpus>& corpus, Split split) {
  return CorpusDataset(
      corpus, split, nullptr,
      [](const std::vector<std::string>& p) {
        std::vector<int64_t> ids;
        for (size_t i = 0; i < p.size(); ++i) ids.push_back(static_cast<int64_t>(i) + 1);
        return ids;
      },
      0);
}

TinyNetImpl::TinyNetImpl() {
  enc = register_module("enc", torch::nn::Linear(6, 8));
  dec = register_module("dec", torch::nn::Linear(8, 6));
  drop = register_module("drop", torch::nn::Dropout(0.2));
}

TinyStage::TinyStage() : net(TinyNet()) {}

LossTerms TinyStage::loss(const CorpusBatch& b) {
  ++calls;
  if (net->is_training()) ++seen;
  auto h = torch::tanh(net->enc(b.motion));
  auto y = net->dec(net->drop(h));
  auto m = b.frame_mask.unsqueeze(-1).to(torch::kFloat);
  auto rec = ((y - b.motion).pow(2) * m).sum() / (m.sum() * 6);
  auto reg = 1e-3 * h.pow(2).mean();
  LossTerms l;
  l.total = rec + reg;
  if (poison_at > 0 && calls == poison_at) l.total = l.total * std::nan("");
  l.terms = {{"rec", rec.detach()}, {"reg", reg.detach()}};
  return l;
}

TrainerOptions tiny_options(const std::string& dir, int epochs, int batch_size) {
  TrainerOptions o;
  o.train.epochs = epochs;
  o.train.batch_size = batch_size;
  o.train.lr = 1e-2;
  o.train.val_every = 1;
  o.train.log_every = 1;
  o.dir = dir;
  o.config_yaml = "train:\n  vqvae:\n    epochs: " + std::to_string(epochs) + "\n    lr: 0.01\n";
  o.seed = 7;
  o.progress = false;
  o.handle_signals = false;
  return o;
}

VqVaeOptions tiny_vq_options(int64_t vertices) {
  VqVaeOptions o(vertices);
  o.hidden(16).layers(1).heads(2).mlp(32).face_quan_num(2).n_embed(8).dropout(0.0);
  return o;
}

PhonemeNetOptions tiny_phonemenet_options(SubjectMode mode, int64_t vertices, int64_t vocab,
                                          int64_t subjects) {
  PhonemeNetOptions o;
  o.text_encoder.vocab_size(vocab).d_model(16).layers(1).heads(2).ffn_dim(32).dropout(0.0).duration_dropout(
      0.0);
  o.aligner.d_model(16).layers(1).heads(2).ffn(32).dropout(0.0);
  o.modulation.subjects(subjects)
      .latent_dim(4)
      .mlp_hidden(8)
      .chunk(2)
      .local_layers(1)
      .local_heads(2)
      .local_ffn(16)
      .dropout(0.0);
  o.vqvae = tiny_vq_options(vertices);
  o.mode(mode);
  return o;
}

std::vector<nlohmann::json> metrics_lines(const std::string& dir, const std::string& kind) {
  std::vector<nlohmann::json> out;
  for (const auto& line : split_lines(read_file_bytes(dir + "/metrics.jsonl"))) {
    if (trim(line).empty()) continue;
    nlohmann::json j = nlohmann::json::parse(line);
    if (kind.empty() || j["kind"] == kind) out.push_back(std::move(j));
  }
  return out;
}

}  // namespace phonemenet::test
