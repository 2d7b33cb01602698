// `phonemenet pretrain encoder`: FastSpeech 2 on flite speech (train/pretrain_encoder.h).
#include "phonemenet/train/pretrain_encoder.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>
#include <memory>
#include <set>

#include "datasets/corpus.h"
#include "datasets/synthetic/corpus_writer.h"
#include "datasets/torch_dataset.h"
#include "phonemenet/config/model_config.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/export/image.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/audio_frontend.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/text/speech.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/stages.h"
#include "phonemenet/train/trainer.h"

namespace phonemenet {

namespace fs = std::filesystem;

namespace pretrain_detail {

constexpr int64_t kRate = 16000, kHop = 160, kFps = 100, kMelWindow = 400;
/// Decoder frames (100 fps) → SpeechBrain mel frames (22050 Hz, hop 256).
constexpr double kSpeechBrainFramesPerFrame = 22050.0 / 256.0 / kFps;

/// pretrain.sentence_source → parsed material (PretrainConfig::sentence_source).
std::shared_ptr<const synth::SentenceMaterial> sentence_material(const std::string& source,
                                                                 const std::string& config_dir,
                                                                 ConfigReader& p) {
  if (source == "builtin" || source == "corpus") {
    const std::string name = source == "builtin" ? "datasets/synthetic/pretrain_sentences.txt"
                                                 : "datasets/synthetic/sentences.txt";
    return std::make_shared<const synth::SentenceMaterial>(
        synth::parse_sentence_material(std::string(resource(name)), name));
  }
  std::string file = source;
  if (!fs::is_regular_file(file) && fs::path(file).is_relative() &&
      fs::is_regular_file(fs::path(config_dir) / file))
    file = (fs::path(config_dir) / file).string();
  if (!fs::is_regular_file(file))
    p.fail("sentence_source", "expected builtin, corpus or a file; no file " + quote(source));
  const std::string text = text_as_utf8(read_file_bytes(file), file);
  bool sections = false;
  for (const auto& line : split_lines(text)) {
    const std::string t = trim(line);
    if (!t.empty() && t[0] == '[') sections = true;
  }
  auto m = std::make_shared<synth::SentenceMaterial>();
  if (sections) {
    try {
      *m = synth::parse_sentence_material(text, file);
    } catch (const Error& e) {
      p.fail("sentence_source", describe_exception(e));
    }
  } else {
    for (const auto& line : split_lines(text)) {
      const std::string t = trim(line);
      if (!t.empty() && t[0] != '#') m->sentences.push_back(t);
    }
  }
  if (m->sentences.empty() && m->templates.empty())
    p.fail("sentence_source", file + " is an empty sentence source (no sentences, no templates)");
  return m;
}

}  // namespace pretrain_detail

using namespace pretrain_detail;

// ---------------------------------------------------------------------------------------------
// Config.

PretrainConfig load_pretrain_config(const std::string& path, const std::string& scale,
                                    const std::vector<std::string>& overrides) {
  if (!fs::is_regular_file(path)) throw ConfigError(path + ": pretraining config not found");
  ConfigSource src = load_config_file(path);
  if (!scale.empty()) apply_config_overlay(src, "scales", scale);
  for (const auto& kv : overrides) apply_override(src, kv);
  PretrainConfig c;
  c.source_file = path;
  c.scale = scale;
  c.train = find_stage_section("encoder")->defaults;  // config/train_config.cpp's table
  ConfigReader root(src);
  root.ignore("scales");
  {
    ConfigReader p = root.section("pretrain");
    c.voices = p.get<std::vector<std::string>>("voices", c.voices);
    if (c.voices.empty())
      p.fail("voices", "at least one flite voice is required (" + join(flite_voices(), ", ") + ")");
    std::set<std::string> seen;
    for (const auto& v : c.voices) {
      const auto& known = flite_voices();
      if (std::find(known.begin(), known.end(), v) == known.end())
        p.fail("voices", "unknown voice " + quote(v) + " (flite has: " + join(known, ", ") + ")");
      if (!seen.insert(v).second) p.fail("voices", "voice " + quote(v) + " is listed twice");
    }
    c.sentences = p.get<int>("sentences", c.sentences);
    if (c.sentences < 4)
      p.fail("sentences", "expected at least 4 sentences (training, validation and test need some), got " +
                              std::to_string(c.sentences));
    c.sentence_source = p.get<std::string>("sentence_source", c.sentence_source);
    c.material = sentence_material(c.sentence_source, fs::path(path).parent_path().string(), p);
    c.held_out = p.get<double>("held_out", c.held_out);
    if (!(c.held_out > 0 && c.held_out <= 0.5)) p.fail("held_out", "expected a share in (0, 0.5]");
    const int64_t sentence_seed = p.get<int64_t>("sentence_seed", 0);
    if (sentence_seed < 0)
      p.fail("sentence_seed", "expected a seed >= 0, got " + std::to_string(sentence_seed));
    c.sentence_seed = static_cast<uint64_t>(sentence_seed);
    c.stretch = p.get<double>("stretch", c.stretch);
    if (!(c.stretch > 0 && std::isfinite(c.stretch))) p.fail("stretch", "expected a positive number");
    c.probe_sentences = p.get<int>("probe_sentences", c.probe_sentences);
    if (c.probe_sentences < 0) p.fail("probe_sentences", "expected >= 0 (0 = every held-out sentence)");
    p.finish();
  }
  {
    ConfigReader m = root.section("model");
    ConfigReader te_reader = m.section("text_encoder");
    const TextEncoderSection te = text_encoder_from(te_reader);
    if (!te.weights.empty())
      m.fail("text_encoder.weights",
             "pretraining starts from random weights; remove the key (got " + quote(te.weights) + ")");
    c.model = FastSpeech2Options(te.options);
    c.symbols = te.symbols;
    ConfigReader dec = m.section("decoder");
    c.model.decoder_layers(dec.get<int64_t>("layers", c.model.decoder_layers()));
    if (c.model.decoder_layers() < 1) dec.fail("layers", "expected >= 1");
    dec.finish();
    ConfigReader var = m.section("variance");
    c.model.variance_kernel(var.get<int64_t>("kernel", c.model.variance_kernel()));
    if (c.model.variance_kernel() < 1 || c.model.variance_kernel() % 2 == 0)
      var.fail("kernel", "expected an odd number >= 1");
    c.model.variance_dropout(var.get<double>("dropout", c.model.variance_dropout()));
    if (!(c.model.variance_dropout() >= 0 && c.model.variance_dropout() < 1))
      var.fail("dropout", "expected [0, 1)");
    var.finish();
    c.model.n_mels(m.get<int64_t>("n_mels", c.model.n_mels()));
    if (c.model.n_mels() < 8 || c.model.n_mels() > 128) m.fail("n_mels", "expected 8..128");
    m.finish();
  }
  {
    ConfigReader t = root.section("train");
    ConfigReader e = t.section("encoder");
    c.train = stage_train_config_from(e, c.train, "encoder");
    t.finish();
  }
  {
    ConfigReader r = root.section("run");
    c.run = run_config_from(r);
  }
  root.finish();
  c.model.voices(static_cast<int64_t>(c.voices.size()));
  c.resolved_yaml = emit_yaml(root.resolved());
  return c;
}

// ---------------------------------------------------------------------------------------------
// Signal processing.

PitchTrack estimate_pitch(const torch::Tensor& wave, int64_t sample_rate, int64_t hop, double f_min,
                          double f_max, double threshold) {
  TORCH_CHECK(wave.dim() == 1, "estimate_pitch: wave must be [N], got ", wave.sizes());
  TORCH_CHECK(sample_rate > 0 && hop > 0 && f_min > 0 && f_max > f_min, "estimate_pitch: bad options");
  const torch::Tensor x = wave.to(torch::kCPU, torch::kFloat).contiguous();
  const int64_t n = x.size(0), frames = 1 + n / hop;
  const int64_t window = static_cast<int64_t>(std::lround(0.04 * static_cast<double>(sample_rate)));
  const int64_t lag_min = std::max<int64_t>(2, static_cast<int64_t>(std::floor(sample_rate / f_max)));
  const int64_t lag_max = std::min<int64_t>(window - 2, static_cast<int64_t>(std::ceil(sample_rate / f_min)));
  TORCH_CHECK(lag_max > lag_min + 2, "estimate_pitch: the window is too short for f_min");
  // Frames centred at k·hop, zero padded at both ends.
  const int64_t half = window / 2;
  const torch::Tensor padded = torch::cat({torch::zeros({half}), x, torch::zeros({window})});
  torch::Tensor fr = padded.unfold(0, window, hop).narrow(0, 0, frames).contiguous();  // [T, W]
  fr = fr - fr.mean(1, true);
  // Cross-correlation r(l) = Σ_{i < W−l} x_i x_{i+l} by FFT; energies of both overlaps by cumsum.
  int64_t nfft = 1;
  while (nfft < 2 * window) nfft *= 2;
  const torch::Tensor spec = torch::fft::rfft(fr, nfft, 1);
  const torch::Tensor r = torch::fft::irfft(spec.abs().pow(2), nfft, 1).narrow(1, 0, window);  // [T, W]
  const torch::Tensor cs = torch::cat({torch::zeros({frames, 1}), fr.pow(2).cumsum(1)}, 1);    // [T, W+1]
  const torch::Tensor rms = (cs.select(1, window) / static_cast<double>(window)).sqrt();
  const double loudest = rms.max().item<double>();
  const torch::Tensor lags = torch::arange(lag_min, lag_max + 1, torch::kLong);
  const torch::Tensor head = cs.index_select(1, window - lags);  // Σ_{i < W−l} x_i²
  const torch::Tensor tail = cs.select(1, window).unsqueeze(1) - cs.index_select(1, lags);  // Σ_{i ≥ l} x_i²
  const torch::Tensor nccf = (r.index_select(1, lags) / (head * tail).clamp_min(1e-12).sqrt()).contiguous();
  PitchTrack out;
  out.f0 = torch::zeros({frames});
  out.voiced = torch::zeros({frames}, torch::kBool);
  const int64_t nl = lags.size(0);
  const float* v = nccf.data_ptr<float>();
  const float* rm = rms.data_ptr<float>();
  float* f0 = out.f0.data_ptr<float>();
  bool* voiced = out.voiced.data_ptr<bool>();
  for (int64_t t = 0; t < frames; ++t) {
    const float* row = v + t * nl;
    int64_t best = 0;
    for (int64_t j = 1; j < nl; ++j)
      if (row[j] > row[best]) best = j;
    if (!(row[best] >= threshold) || !(rm[t] > loudest * std::pow(10.0, -50.0 / 20.0))) continue;
    int64_t pick = best;  // the smallest local maximum close to the best one
    for (int64_t j = 1; j + 1 < nl && j < best; ++j)
      if (row[j] >= row[j - 1] && row[j] >= row[j + 1] && row[j] >= 0.85 * row[best]) {
        pick = j;
        break;
      }
    double lag = static_cast<double>(lag_min + pick);
    if (pick > 0 && pick + 1 < nl) {
      const double a = row[pick - 1], b = row[pick], c = row[pick + 1];
      const double den = a - 2 * b + c;
      if (den < 0) lag += std::clamp(0.5 * (a - c) / den, -0.5, 0.5);
    }
    f0[t] = static_cast<float>(static_cast<double>(sample_rate) / lag);
    voiced[t] = true;
  }
  return out;
}

torch::Tensor frame_log_energy(const torch::Tensor& wave, int64_t hop, int64_t window) {
  TORCH_CHECK(wave.dim() == 1 && hop > 0 && window > 0, "frame_log_energy: wave [N], hop and window > 0");
  const torch::Tensor x = wave.to(torch::kCPU, torch::kFloat);
  const int64_t frames = 1 + x.size(0) / hop, half = window / 2;
  const torch::Tensor padded = torch::cat({torch::zeros({half}), x, torch::zeros({window})});
  const torch::Tensor fr = padded.unfold(0, window, hop).narrow(0, 0, frames);
  return (fr.pow(2).mean(1) + 1e-8).log();
}

torch::Tensor interpolated_log_f0(const PitchTrack& track) {
  const int64_t n = track.f0.size(0);
  torch::Tensor out = torch::zeros({n});
  float* o = out.data_ptr<float>();
  const torch::Tensor f = track.f0.contiguous();
  const torch::Tensor vv = track.voiced.contiguous();
  const float* f0 = f.data_ptr<float>();
  const bool* v = vv.data_ptr<bool>();
  int64_t prev = -1;
  for (int64_t t = 0; t < n; ++t) {
    if (!v[t]) continue;
    o[t] = std::log(f0[t]);
    if (prev < 0) {
      for (int64_t k = 0; k < t; ++k) o[k] = o[t];
    } else {
      for (int64_t k = prev + 1; k < t; ++k)
        o[k] = o[prev] + (o[t] - o[prev]) * static_cast<float>(k - prev) / static_cast<float>(t - prev);
    }
    prev = t;
  }
  if (prev >= 0)
    for (int64_t k = prev + 1; k < n; ++k) o[k] = o[prev];
  return out;
}

torch::Tensor phone_means(const torch::Tensor& values, const torch::Tensor& frames) {
  TORCH_CHECK(frames.dim() == 1 && frames.scalar_type() == torch::kLong,
              "phone_means: frames must be int64 [S]");
  const int64_t total = frames.sum().item<int64_t>();
  TORCH_CHECK(values.size(0) == total, "phone_means: ", values.size(0),
              " frames of values, durations sum to ", total);
  const torch::Tensor idx = torch::repeat_interleave(torch::arange(frames.size(0), frames.options()), frames);
  std::vector<int64_t> shape = values.sizes().vec();
  shape[0] = frames.size(0);
  torch::Tensor sums = torch::zeros(shape, values.options());
  sums.index_add_(0, idx, values);
  torch::Tensor counts = frames.to(values.scalar_type()).clamp_min(1);
  for (int64_t d = 1; d < values.dim(); ++d) counts = counts.unsqueeze(-1);
  return sums / counts;
}

ProbeScore linear_probe(const torch::Tensor& features, const torch::Tensor& labels,
                        const torch::Tensor& train, int64_t steps) {
  TORCH_CHECK(features.dim() == 2 && labels.dim() == 1 && train.dim() == 1 &&
                  labels.size(0) == features.size(0) && train.size(0) == features.size(0),
              "linear_probe: features [N, C], labels [N], train [N]");
  torch::NoGradGuard outer;
  const torch::Tensor tr = train.to(torch::kBool), te = tr.logical_not();
  ProbeScore s;
  s.train_rows = tr.sum().item<int64_t>();
  s.test_rows = te.sum().item<int64_t>();
  if (s.train_rows == 0 || s.test_rows == 0) throw DataError("phone probe: no training or no held rows");
  const int64_t k = labels.max().item<int64_t>() + 1;
  s.classes = k;
  const torch::Tensor x_all = features.to(torch::kFloat);
  const torch::Tensor mean = x_all.index({tr}).mean(0), std = x_all.index({tr}).std(0).clamp_min(1e-6);
  const torch::Tensor x = (x_all - mean) / std;
  const torch::Tensor xtr = x.index({tr}), ytr = labels.index({tr}), xte = x.index({te}),
                      yte = labels.index({te});
  torch::Tensor w = torch::zeros({x.size(1), k}, torch::requires_grad());
  torch::Tensor b = torch::zeros({k}, torch::requires_grad());
  torch::optim::Adam opt({w, b}, torch::optim::AdamOptions(0.05).weight_decay(1e-4));
  for (int64_t i = 0; i < steps; ++i) {
    torch::AutoGradMode on(true);
    opt.zero_grad();
    const torch::Tensor loss = torch::nn::functional::cross_entropy(xtr.matmul(w) + b, ytr);
    loss.backward();
    opt.step();
  }
  const torch::Tensor pred = (xte.matmul(w) + b).argmax(1);
  s.accuracy = pred.eq(yte).to(torch::kDouble).mean().item<double>();
  const torch::Tensor counts = torch::bincount(ytr, {}, k);
  const int64_t majority = counts.argmax().item<int64_t>();
  s.majority = yte.eq(majority).to(torch::kDouble).mean().item<double>();
  return s;
}

// ---------------------------------------------------------------------------------------------
// The speech corpus.

namespace pretrain_detail {

struct SpeechCorpus {
  std::shared_ptr<PreparedCorpus> corpus;
  std::vector<std::string> sentences;
  nlohmann::json stats;  ///< normalisation statistics and counts (pretrain.json `data`)
  torch::Tensor mel_mean, mel_std;
};

/// One sentence spoken by one voice (flite): its phones, durations and features [T, m + 2] (log-mel,
/// log F0, log energy; not normalised), the voiced frames, the frames padded at the end, the seconds.
struct Spoken {
  Sample sample;
  torch::Tensor voiced;
  int64_t padded = 0;
  double seconds = 0;
};

Spoken spoken_sample(const PretrainConfig& cfg, LogMel& logmel, const std::string& sentence, size_t i,
                     size_t v) {
  const int64_t m = cfg.model.n_mels();
  int64_t padded = 0;
  SpokenText st;
  try {
    st = speak_text(sentence, cfg.voices[v], cfg.stretch);
  } catch (const Error& e) {
    throw DataError("pretrain: sentence " + std::to_string(i + 1) + " " + quote(sentence) + ", voice " +
                    cfg.voices[v] + ": " + describe_exception(e));
  }
  const torch::Tensor wave = st.audio.samples.reshape({-1}).to(torch::kFloat);
  if (!torch::isfinite(wave).all().item<bool>())
    throw DataError("pretrain: flite voice " + cfg.voices[v] + " made non-finite samples for " +
                    quote(sentence));
  Sample s;
  s.subject = static_cast<int64_t>(v);
  s.utterance = cfg.voices[v] + "/sent_" + std::to_string(i + 1);
  s.text = sentence;
  s.phones = st.timing.phone_symbols();
  std::vector<double> phone_seconds;
  for (const auto& p : st.timing.phones) phone_seconds.push_back(p.end - p.start);
  s.durations = durations_to_frames(phone_seconds, static_cast<int>(kFps));
  s.fps = static_cast<int>(kFps);
  int64_t t = 0;
  for (int64_t d : s.durations) t += d;
  if (t < 1) throw DataError("pretrain: " + s.utterance + " is empty");
  torch::Tensor mel = logmel(wave.unsqueeze(0)).squeeze(0);  // [1 + N/hop, m]
  const PitchTrack pitch = estimate_pitch(wave, kRate, kHop);
  torch::Tensor lf0 = interpolated_log_f0(pitch);
  torch::Tensor energy = frame_log_energy(wave, kHop, kMelWindow);
  torch::Tensor voiced = pitch.voiced;
  if (mel.size(0) < t) {  // the phones may end a frame after the last full mel frame
    padded = t - mel.size(0);
    const int64_t extra = t - mel.size(0);
    mel = torch::cat({mel, mel.narrow(0, mel.size(0) - 1, 1).expand({extra, m})});
    lf0 = torch::cat({lf0, lf0.narrow(0, lf0.size(0) - 1, 1).expand({extra})});
    energy = torch::cat({energy, energy.narrow(0, energy.size(0) - 1, 1).expand({extra})});
    voiced = torch::cat({voiced, torch::zeros({extra}, torch::kBool)});
  }
  mel = mel.narrow(0, 0, t);
  lf0 = lf0.narrow(0, 0, t);
  energy = energy.narrow(0, 0, t);
  voiced = voiced.narrow(0, 0, t);
  s.deltas = torch::cat({mel, lf0.unsqueeze(1), energy.unsqueeze(1)}, 1).contiguous();
  if (!torch::isfinite(s.deltas).all().item<bool>())
    throw DataError("pretrain: non-finite features for " + s.utterance + " " + quote(s.text));
  Spoken out;
  out.seconds = st.timing.total_seconds;
  out.sample = std::move(s);
  out.voiced = voiced;
  out.padded = padded;
  return out;
}

/// The speech of every sentence and voice, normalised (training statistics). `probe_only`: only the
/// held-out sentences of the first voice, not normalised (what the probes need).
SpeechCorpus build_speech_corpus(const PretrainConfig& cfg, bool probe_only = false) {
  const auto t0 = std::chrono::steady_clock::now();
  SpeechCorpus sc;
  try {
    sc.sentences = synth::corpus_sentences(cfg.sentences, cfg.sentence_seed, *cfg.material);
  } catch (const Error& e) {
    throw ConfigError(cfg.source_file + ": pretrain.sentences: " + std::to_string(cfg.sentences) +
                      " sentences from pretrain.sentence_source " + quote(cfg.sentence_source) + ": " +
                      describe_exception(e));
  }
  if (sc.sentences.empty())
    throw ConfigError(cfg.source_file + ": pretrain.sentences: the sentence source is empty");
  const std::vector<std::string> splits =
      synth::assign_sentence_splits(cfg.sentences, cfg.held_out, cfg.sentence_seed);
  auto pc = std::make_shared<PreparedCorpus>();
  pc->format = "flite";
  pc->motion_kind = "deltas";
  pc->fps = static_cast<int>(kFps);
  pc->subjects = cfg.voices;
  AudioFrontendOptions mo;
  mo.n_mels(cfg.model.n_mels()).n_fft(kMelWindow).hop(kHop).sample_rate(kRate);
  LogMel logmel(mo);
  logmel->eval();
  const int64_t m = cfg.model.n_mels();
  size_t total = sc.sentences.size() * cfg.voices.size();
  if (probe_only)
    total = static_cast<size_t>(
        std::count_if(splits.begin(), splits.end(), [](const std::string& x) { return x != "train"; }));
  size_t done = 0, next_report = total / 10;
  double seconds = 0;
  int64_t padded_frames = 0, voiced_frames = 0, all_frames = 0;
  std::vector<double> f0_sum(cfg.voices.size(), 0), f0_sq(cfg.voices.size(), 0), f0_n(cfg.voices.size(), 0);
  torch::NoGradGuard no_grad;
  for (size_t i = 0; i < sc.sentences.size(); ++i) {
    const Split split = split_from_name(splits[i]);
    if (probe_only && split == Split::kTrain) continue;
    for (size_t v = 0; v < (probe_only ? 1 : cfg.voices.size()); ++v) {
      Spoken sp = spoken_sample(cfg, logmel, sc.sentences[i], i, v);
      Sample& s = sp.sample;
      const int64_t t = s.deltas.size(0);
      const torch::Tensor lf0 = s.deltas.select(1, m), voiced = sp.voiced;
      padded_frames += sp.padded;
      if (split == Split::kTrain) {
        const torch::Tensor lv = lf0.index({voiced});
        f0_sum[v] += lv.sum().item<double>();
        f0_sq[v] += lv.pow(2).sum().item<double>();
        f0_n[v] += static_cast<double>(lv.size(0));
      }
      voiced_frames += voiced.sum().item<int64_t>();
      all_frames += t;
      seconds += sp.seconds;
      pc->samples.push_back(std::move(s));
      pc->splits.push_back(split);
      ++done;
      if (total >= 10 && done >= next_report) {
        spdlog::info(
            "pretrain: speech {}/{} ({:.0f} s of speech, {})", done, total, seconds,
            format_duration(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()));
        next_report += total / 10;
      }
    }
  }
  if (probe_only) {
    sc.corpus = pc;
    return sc;
  }
  // Normalisation from the training split.
  std::vector<torch::Tensor> train_rows;
  for (size_t i = 0; i < pc->samples.size(); ++i)
    if (pc->splits[i] == Split::kTrain) train_rows.push_back(pc->samples[i].deltas);
  if (train_rows.empty())
    throw DataError("pretrain: the training split is empty (pretrain.held_out too large?)");
  const torch::Tensor all = torch::cat(train_rows);
  sc.mel_mean = all.narrow(1, 0, m).mean(0);
  sc.mel_std = all.narrow(1, 0, m).std(0).clamp_min(1e-3);
  const double e_mean = all.select(1, m + 1).mean().item<double>();
  const double e_std = std::max(1e-3, all.select(1, m + 1).std().item<double>());
  std::vector<double> f0_mean(cfg.voices.size()), f0_std(cfg.voices.size());
  nlohmann::json voices = nlohmann::json::object();
  for (size_t v = 0; v < cfg.voices.size(); ++v) {
    if (f0_n[v] < 10)
      throw DataError("pretrain: voice " + cfg.voices[v] + " has " +
                      std::to_string(static_cast<int64_t>(f0_n[v])) +
                      " voiced training frames: the pitch estimator found no voice");
    f0_mean[v] = f0_sum[v] / f0_n[v];
    f0_std[v] = std::sqrt(std::max(1e-6, f0_sq[v] / f0_n[v] - f0_mean[v] * f0_mean[v]));
    voices[cfg.voices[v]] = {{"log_f0_mean", f0_mean[v]},
                             {"log_f0_std", f0_std[v]},
                             {"median_f0_hz_approx", std::exp(f0_mean[v])}};
  }
  for (auto& s : pc->samples) {
    torch::Tensor d = s.deltas;
    d.narrow(1, 0, m).sub_(sc.mel_mean).div_(sc.mel_std);
    const size_t v = static_cast<size_t>(s.subject);
    d.select(1, m).sub_(f0_mean[v]).div_(f0_std[v]);
    d.select(1, m + 1).sub_(e_mean).div_(e_std);
  }
  int64_t n_train = 0, n_val = 0, n_test = 0;
  for (Split s : pc->splits) (s == Split::kTrain ? n_train : s == Split::kVal ? n_val : n_test)++;
  pc->utterances = static_cast<int64_t>(pc->samples.size());
  pc->source_frames = all_frames;
  sc.stats = {
      {"sentences", sc.sentences.size()},
      {"utterances", pc->samples.size()},
      {"train_utterances", n_train},
      {"val_utterances", n_val},
      {"test_utterances", n_test},
      {"speech_seconds", seconds},
      {"frames", all_frames},
      {"voiced_fraction", all_frames > 0 ? static_cast<double>(voiced_frames) / all_frames : 0.0},
      {"padded_frames", padded_frames},
      {"energy_mean", e_mean},
      {"energy_std", e_std},
      {"voices", voices},
      {"build_seconds", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count()}};
  sc.corpus = pc;
  return sc;
}

/// Per-phone means of the pitch and energy columns of a batch ([B, T, m + 2]) → [B, S] each.
std::pair<torch::Tensor, torch::Tensor> batch_phone_variance(const CorpusBatch& b, int64_t m) {
  // Each row's durations sum to its frames (CorpusBatch); padded phones have 0 frames, so mean 0.
  std::vector<torch::Tensor> rows;
  for (int64_t i = 0; i < b.durations.size(0); ++i) {
    const torch::Tensor d = b.durations[i];
    rows.push_back(phone_means(b.motion[i].narrow(0, 0, d.sum().item<int64_t>()).narrow(1, m, 2), d));
  }
  const torch::Tensor v = torch::stack(rows);  // [B, S, 2]
  return {v.select(2, 0), v.select(2, 1)};
}

class EncoderStage : public TrainStage {
 public:
  EncoderStage(FastSpeech2 model, int64_t n_mels) : model_(std::move(model)), m_(n_mels) {}
  std::string name() const override { return "encoder"; }
  torch::nn::Module& module() override { return *model_; }
  std::vector<torch::Tensor> trainable_parameters() override { return requiring_grad(*model_); }
  void set_training(bool training) override { model_->train(training); }
  LossTerms loss(const CorpusBatch& b) override {
    const auto [pitch, energy] = batch_phone_variance(b, m_);
    const torch::Tensor lengths = b.phone_mask.sum(1);
    const FastSpeech2Output out =
        model_->forward(b.phone_ids, lengths, b.durations, b.subject, pitch, energy);
    const torch::Tensor fm = b.frame_mask.unsqueeze(-1).to(torch::kFloat);
    const torch::Tensor target = b.motion.narrow(2, 0, m_);
    const torch::Tensor mel =
        ((out.mel - target).abs() * fm).sum() / (fm.sum() * static_cast<double>(m_)).clamp_min(1);
    const torch::Tensor pm = b.phone_mask.to(torch::kFloat);
    const torch::Tensor vm = (b.phone_mask & b.durations.gt(0)).to(torch::kFloat);
    const torch::Tensor dur_target = torch::log1p(b.durations.to(torch::kFloat) * kSpeechBrainFramesPerFrame);
    const torch::Tensor dur = ((out.log_durations - dur_target).pow(2) * pm).sum() / pm.sum().clamp_min(1);
    const torch::Tensor p = ((out.pitch - pitch).pow(2) * vm).sum() / vm.sum().clamp_min(1);
    const torch::Tensor e = ((out.energy - energy).pow(2) * vm).sum() / vm.sum().clamp_min(1);
    LossTerms l;
    l.total = mel + dur + p + e;
    l.terms = {{"mel", mel}, {"duration", dur}, {"pitch", p}, {"energy", e}};
    return l;
  }

 private:
  FastSpeech2 model_;
  int64_t m_;
};

/// A colour for v in [0, 1] (a dark-blue → teal → yellow ramp).
void ramp(double v, uint8_t* rgb) {
  static const double stops[5][3] = {
      {13, 8, 60}, {60, 60, 150}, {30, 140, 140}, {120, 200, 80}, {250, 230, 40}};
  v = std::clamp(v, 0.0, 1.0) * 4.0;
  const int i = std::min(3, static_cast<int>(v));
  const double f = v - i;
  for (int c = 0; c < 3; ++c)
    rgb[c] = static_cast<uint8_t>(stops[i][c] + (stops[i + 1][c] - stops[i][c]) * f);
}

/// Two mel spectrograms [T, m] (normalised) stacked, labelled, time left to right, low bands at the bottom.
Image mel_figure(const torch::Tensor& top, const torch::Tensor& bottom, const std::string& title,
                 const std::string& top_label, const std::string& bottom_label) {
  const int64_t t = top.size(0), m = top.size(1);
  const int sx = static_cast<int>(std::max<int64_t>(1, 900 / std::max<int64_t>(1, t)));
  const int sy = static_cast<int>(std::max<int64_t>(1, 160 / m));
  const int w = static_cast<int>(t) * sx, h = static_cast<int>(m) * sy, pad = 24;
  Image img(std::max(w, 400) + 2 * 8, 2 * (h + pad) + pad, 255, 255, 255);
  const double lo = -2.5, hi = 2.5;
  auto draw = [&](const torch::Tensor& mel, int y0) {
    const torch::Tensor c = mel.to(torch::kFloat).contiguous();
    const float* p = c.data_ptr<float>();
    for (int64_t i = 0; i < t; ++i)
      for (int64_t j = 0; j < m; ++j) {
        uint8_t rgb[3];
        ramp((p[i * m + j] - lo) / (hi - lo), rgb);
        for (int a = 0; a < sx; ++a)
          for (int bb = 0; bb < sy; ++bb) {
            uint8_t* px =
                img.pixel(8 + static_cast<int>(i) * sx + a, y0 + static_cast<int>(m - 1 - j) * sy + bb);
            px[0] = rgb[0], px[1] = rgb[1], px[2] = rgb[2];
          }
      }
  };
  draw_text(img, 8, 4, title, 1, 0, 0, 0);
  draw_text(img, 8, pad - 10 + 4, top_label, 1, 0, 0, 0);
  draw(top, pad + 4);
  draw_text(img, 8, pad + h + pad - 10 + 4, bottom_label, 1, 0, 0, 0);
  draw(bottom, 2 * pad + h + 4);
  return img;
}

/// Encoder embeddings of a sample's phones: [S, C] (eval mode, no grad).
torch::Tensor embed(TextEncoder& enc, const std::vector<int64_t>& ids, const torch::Device& device) {
  torch::NoGradGuard g;
  const torch::Tensor tokens = torch::tensor(ids, torch::kLong).unsqueeze(0).to(device);
  const torch::Tensor len = torch::tensor({static_cast<int64_t>(ids.size())}, torch::kLong).to(device);
  return enc->encode(tokens, len).hidden.squeeze(0).to(torch::kCPU);
}

/// Ridge regression (λ = 1e-3 · rows, features standardised) of targets [N, K] from features [N, C]
/// fitted on `train` rows, scored on the others: R² per column (about the held rows' mean), averaged.
double ridge_r2(const torch::Tensor& features, const torch::Tensor& targets, const torch::Tensor& train) {
  torch::NoGradGuard g;
  const torch::Tensor tr = train.to(torch::kBool), te = tr.logical_not();
  const torch::Tensor x = features.to(torch::kDouble);
  const torch::Tensor y = targets.to(torch::kDouble).reshape({features.size(0), -1});
  const torch::Tensor mean = x.index({tr}).mean(0), std = x.index({tr}).std(0).clamp_min(1e-6);
  const torch::Tensor xs = torch::cat({(x - mean) / std, torch::ones({x.size(0), 1}, x.options())}, 1);
  const torch::Tensor a = xs.index({tr}), b = y.index({tr});
  const double lambda = 1e-3 * static_cast<double>(a.size(0));
  torch::Tensor reg = torch::eye(a.size(1), x.options()) * lambda;
  reg.index_put_({a.size(1) - 1, a.size(1) - 1}, 0.0);  // no penalty on the intercept
  const torch::Tensor w = torch::linalg_solve(a.t().matmul(a) + reg, a.t().matmul(b));
  const torch::Tensor pred = xs.index({te}).matmul(w), truth = y.index({te});
  const torch::Tensor sse = (pred - truth).pow(2).sum(0);
  const torch::Tensor sst = (truth - truth.mean(0)).pow(2).sum(0).clamp_min(1e-12);
  return (1 - sse / sst).mean().item<double>();
}

/// Probes of one encoder (fitted on the validation sentences, scored on the test sentences; the first
/// voice's utterances, whose tokens are every voice's): linear classifiers of the phone, the previous and
/// the next phone, and ridge regressions of the phone's mean log-mel (`mel`, R² over the bands) and its
/// log duration (`duration`) from its embedding.
nlohmann::json probe_encoder(TextEncoder& enc, const PreparedCorpus& pc, const Tokenizer& tok, int limit,
                             const torch::Device& device, int64_t n_mels) {
  enc->eval();
  std::vector<torch::Tensor> feats, mels, durs;
  std::vector<int64_t> ident, prev, next;
  std::vector<int64_t> is_train;  // 1 = a validation sentence's phone (fits the probes)
  int used_val = 0, used_test = 0;
  for (size_t i = 0; i < pc.samples.size(); ++i) {
    const Sample& s = pc.samples[i];
    if (s.subject != 0 || pc.splits[i] == Split::kTrain) continue;
    const bool tr = pc.splits[i] == Split::kVal;
    if (limit > 0 && (tr ? used_val : used_test) >= limit) continue;
    (tr ? used_val : used_test)++;
    const std::vector<int64_t> ids = tok.encode(s.phones);
    feats.push_back(embed(enc, ids, device));
    const torch::Tensor d = torch::tensor(s.durations, torch::kLong);
    mels.push_back(phone_means(s.deltas.narrow(1, 0, n_mels), d));
    durs.push_back(torch::log1p(d.to(torch::kFloat)));
    for (size_t k = 0; k < ids.size(); ++k) {
      ident.push_back(ids[k]);
      prev.push_back(k == 0 ? tok.pad_id() : ids[k - 1]);
      next.push_back(k + 1 == ids.size() ? tok.pad_id() : ids[k + 1]);
      is_train.push_back(tr);
    }
  }
  const torch::Tensor x = torch::cat(feats);
  const torch::Tensor train = torch::tensor(is_train).to(torch::kBool);
  nlohmann::json j = {{"val_sentences", used_val}, {"test_sentences", used_test}};
  for (const auto& [name, labels] : std::vector<std::pair<std::string, std::vector<int64_t>*>>{
           {"identity", &ident}, {"previous", &prev}, {"next", &next}}) {
    const ProbeScore s = linear_probe(x, torch::tensor(*labels, torch::kLong), train);
    j[name] = {{"accuracy", s.accuracy},
               {"majority", s.majority},
               {"train_rows", s.train_rows},
               {"test_rows", s.test_rows},
               {"classes", s.classes}};
  }
  // Regressions over the phones that have frames (a 0-frame phone has no mel).
  const torch::Tensor has = torch::cat(durs).gt(0);
  const torch::Tensor xr = x.index({has}), trr = train.index({has});
  const int64_t rows = has.sum().item<int64_t>();
  j["mel"] = {{"r2", ridge_r2(xr, torch::cat(mels).index({has}), trr)}, {"rows", rows}};
  j["duration"] = {{"r2", ridge_r2(xr, torch::cat(durs).index({has}), trr)}, {"rows", rows}};
  return j;
}

}  // namespace pretrain_detail

// ---------------------------------------------------------------------------------------------

nlohmann::json probe_encoder_file(const PretrainConfig& cfg, const std::string& encoder_file) {
  const auto t0 = std::chrono::steady_clock::now();
  const torch::Device device(cfg.run.device);
  const Tokenizer tok(cfg.symbols);
  TextEncoderOptions eo = cfg.model.encoder();
  eo.vocab_size(tok.size()).padding_idx(tok.pad_id());
  // The random encoder the pretraining started from: FastSpeech2 builds its TextEncoder first, right
  // after pretrain_encoder seeds torch with run.seed.
  torch::manual_seed(static_cast<uint64_t>(cfg.run.seed));
  TextEncoder random(eo);
  TextEncoder pretrained(eo);
  TextEncoderSection section;  // checked as model.text_encoder.weights is: symbols, layout
  section.options = eo;
  section.weights = encoder_file;
  section.frozen = true;
  section.symbols = cfg.symbols;
  load_text_encoder_weights(*pretrained, section);
  random->to(device);
  pretrained->to(device);
  spdlog::info("probe: speech of the held-out sentences ({})", cfg.voices.front());
  const SpeechCorpus sc = build_speech_corpus(cfg, true);
  const int64_t m = cfg.model.n_mels();
  nlohmann::json j = {
      {"encoder", encoder_file},
      {"voice", cfg.voices.front()},
      {"pretrained", probe_encoder(pretrained, *sc.corpus, tok, cfg.probe_sentences, device, m)},
      {"random", probe_encoder(random, *sc.corpus, tok, cfg.probe_sentences, device, m)}};
  j["seconds"] = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  for (const char* k : {"identity", "previous", "next"})
    spdlog::info("probe: {:<8} accuracy pretrained {:.3f}  random {:.3f}  (majority {:.3f})", k,
                 j["pretrained"][k]["accuracy"].get<double>(), j["random"][k]["accuracy"].get<double>(),
                 j["pretrained"][k]["majority"].get<double>());
  for (const char* k : {"mel", "duration"})
    spdlog::info("probe: {:<8} R2 pretrained {:.3f}  random {:.3f}", k,
                 j["pretrained"][k]["r2"].get<double>(), j["random"][k]["r2"].get<double>());
  return j;
}

void write_probe_report(const nlohmann::json& probe, const std::string& dir, const std::string& python) {
  fs::create_directories(dir + "/figures");
  write_file_atomic(dir + "/probe.json", probe.dump(2) + "\n");
  const int rc = run_bundled_script(python, "scripts/plot_probe.py", dir + "/figures/.plot_probe.py",
                                    {dir + "/probe.json", "--out", dir + "/figures/probe.png"});
  if (rc != 0)
    spdlog::warn("probe: {}/figures/probe.png not drawn ({} exit {}; needs python3-matplotlib)", dir, python,
                 rc);
}

nlohmann::json pretrain_encoder(const PretrainConfig& cfg, const PretrainOptions& o) {
  if (o.out.empty()) throw ConfigError("pretrain encoder: --out is required");
  fs::create_directories(o.out);
  auto lock = lock_run_dir(o.out, "pretrain encoder");
  add_log_file(o.out + "/train.log");
  const torch::Device device(cfg.run.device);
  spdlog::info("pretrain encoder: {} sentences x {} voices ({}), scale {}, -> {}", cfg.sentences,
               cfg.voices.size(), join(cfg.voices, ", "), cfg.scale.empty() ? "(none)" : cfg.scale, o.out);
  SpeechCorpus sc = build_speech_corpus(cfg);
  spdlog::info("pretrain encoder: {} utterances, {:.0f} s of speech built in {}",
               sc.stats["utterances"].get<int64_t>(), sc.stats["speech_seconds"].get<double>(),
               format_duration(sc.stats["build_seconds"].get<double>()));
  auto tokenizer = std::make_shared<const Tokenizer>(cfg.symbols);
  FastSpeech2Options mo = cfg.model;
  TextEncoderOptions eo = mo.encoder();
  eo.vocab_size(tokenizer->size()).padding_idx(tokenizer->pad_id());
  mo.encoder(eo);
  // Seeded here so that probe_encoder_file rebuilds the same random initialisation (the probes' baseline).
  torch::manual_seed(static_cast<uint64_t>(cfg.run.seed));
  FastSpeech2 model(mo);
  model->to(device);
  EncoderStage stage(model, mo.n_mels());
  CorpusDataset train(sc.corpus, Split::kTrain, nullptr, tokenizer, true);
  std::optional<CorpusDataset> val;
  val.emplace(sc.corpus, Split::kVal, nullptr, tokenizer, true);
  TrainerOptions to;
  to.train = cfg.train;
  to.dir = o.out;
  to.config_yaml = cfg.resolved_yaml;
  to.device = device;
  to.seed = static_cast<uint64_t>(cfg.run.seed);
  to.resume = o.resume;
  to.progress = o.progress;
  to.dir_locked = true;
  to.run_info = {{"family", "fastspeech2"}, {"scale", cfg.scale},
                 {"voices", cfg.voices},    {"symbols", symbol_table_name(cfg.symbols)},
                 {"git", o.git_revision},   {"data", sc.stats}};
  Trainer trainer(stage, train, val, to);
  const auto t_train = std::chrono::steady_clock::now();
  const TrainResult r = trainer.run();
  const double train_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t_train).count();
  nlohmann::json report = {{"config", cfg.source_file},
                           {"scale", cfg.scale},
                           {"data", sc.stats},
                           {"train", r.json()},
                           {"train_seconds", train_seconds},
                           {"interrupted", r.interrupted}};
  if (r.interrupted) return report;
  const std::string best = o.out + "/checkpoints/best.pt", last = o.out + "/checkpoints/last.pt";
  const std::string chosen = fs::is_regular_file(best) ? best : last;
  load_checkpoint(chosen, *model, nullptr);
  model->eval();
  // encoder.safetensors: the text encoder's own names (model.text_encoder.weights' layout).
  std::vector<std::pair<std::string, torch::Tensor>> tensors;
  for (auto& [name, t] : named_tensors(*model->text_encoder))
    tensors.emplace_back(name, t.detach().to(torch::kCPU).contiguous());
  const std::map<std::string, std::string> meta = {
      {"format", "phonemenet-text-encoder"},
      {"producer", "phonemenet pretrain encoder " + o.git_revision},
      {"symbols", symbol_table_name(cfg.symbols)},
      {"d_model", std::to_string(eo.d_model())},
      {"layers", std::to_string(eo.layers())},
      {"heads", std::to_string(eo.heads())},
      {"ffn", std::to_string(eo.ffn_dim())},
      {"voices", join(cfg.voices, ",")},
      {"sentences", std::to_string(cfg.sentences)},
      {"checkpoint", fs::path(chosen).filename().string()},
      {"steps", std::to_string(r.steps)}};
  write_file_atomic(o.out + "/encoder.safetensors", encode_safetensors(tensors, meta));
  report["encoder"] = o.out + "/encoder.safetensors";
  report["checkpoint"] = chosen;
  // Probes: the pretrained encoder against the random one it started from.
  const nlohmann::json probe = probe_encoder_file(cfg, o.out + "/encoder.safetensors");
  write_probe_report(probe, o.out, o.python);
  report["probe"] = probe;
  // figures/mel.png: the first test utterance, flite's mel above the model's (true durations, predicted
  // pitch and energy).
  fs::create_directories(o.out + "/figures");
  const PreparedCorpus& pc = *sc.corpus;
  for (size_t i = 0; i < pc.samples.size(); ++i) {
    if (pc.splits[i] != Split::kTest) continue;
    const Sample& s = pc.samples[i];
    torch::NoGradGuard g;
    const std::vector<int64_t> ids = tokenizer->encode(s.phones);
    const FastSpeech2Output out =
        model->forward(torch::tensor(ids, torch::kLong).unsqueeze(0).to(device),
                       torch::tensor({static_cast<int64_t>(ids.size())}, torch::kLong).to(device),
                       torch::tensor(s.durations, torch::kLong).unsqueeze(0).to(device),
                       torch::tensor({s.subject}, torch::kLong).to(device));
    const torch::Tensor truth = s.deltas.narrow(1, 0, mo.n_mels());
    const torch::Tensor pred = out.mel.squeeze(0).to(torch::kCPU);
    const double l1 = (pred - truth).abs().mean().item<double>();
    const std::string title = "held-out: " + s.text + " (" + cfg.voices[static_cast<size_t>(s.subject)] + ")";
    write_png(o.out + "/figures/mel.png",
              mel_figure(truth, pred, title, "flite (normalised log-mel)",
                         fmt::format("FastSpeech 2, true durations, predicted pitch/energy: L1 {:.3f}", l1)));
    report["mel_figure"] = {{"file", o.out + "/figures/mel.png"}, {"utterance", s.utterance}, {"l1", l1}};
    break;
  }
  // figures/loss.png through `phonemenet plot`'s script (skipped with a warning without matplotlib).
  const std::string png = o.out + "/figures/loss.png";
  const int rc = run_bundled_script(o.python, "scripts/plot_runs.py", o.out + "/figures/.plot_runs.py",
                                    {o.out, "--out", png});
  if (rc != 0)
    spdlog::warn("pretrain encoder: {} not drawn ({} exit {}; needs python3-matplotlib)", png, o.python, rc);
  else
    report["loss_figure"] = png;
  write_file_atomic(o.out + "/pretrain.json", report.dump(2) + "\n");
  return report;
}

}  // namespace phonemenet
