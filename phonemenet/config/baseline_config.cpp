#include "phonemenet/config/baseline_config.h"

#include <algorithm>
#include <string>

#include "phonemenet/config/checks.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {

namespace baseline_config_detail {

using config_checks::divides;
using config_checks::non_negative;
using config_checks::positive;
using config_checks::probability;

/// The sizes FaceFormer and CodeTalker share (their decoders are the same kind of transformer).
template <class Options>
void read_decoder_sizes(ConfigReader& r, Options& o) {
  o.d_model(positive(r, "d_model", o.d_model(), 2));
  if (o.d_model() % 2 != 0) r.fail("d_model", "expected an even width, got " + std::to_string(o.d_model()));
  o.layers(positive(r, "layers", o.layers()));
  o.heads(positive(r, "heads", o.heads()));
  divides(r, "heads", o.heads(), o.d_model(), "d_model");
  o.ffn(positive(r, "ffn", o.ffn(), 0));
  o.dropout(probability(r, "dropout", o.dropout()));
  o.period(positive(r, "period", o.period()));
  o.max_frames(positive(r, "max_frames", o.max_frames()));
}

}  // namespace baseline_config_detail

AudioFrontendOptions audio_frontend_from(ConfigReader& r, std::string& weights) {
  using namespace baseline_config_detail;  // NOLINT: function scope
  AudioFrontendOptions o;
  o.kind(r.choice("kind", o.kind(), audio_frontend_kinds()));
  o.n_fft(positive(r, "n_fft", o.n_fft(), 2));
  o.hop(positive(r, "hop", o.hop()));
  o.n_mels(positive(r, "n_mels", o.n_mels()));
  o.f_min(non_negative(r, "f_min", o.f_min()));
  o.f_max(non_negative(r, "f_max", o.f_max()));
  if (o.f_max() > 0 && o.f_max() <= o.f_min())
    r.fail("f_max", "expected 0 (Nyquist) or a frequency above f_min " + std::to_string(o.f_min()));
  if (o.f_max() > o.sample_rate() / 2.0)
    r.fail("f_max", "expected at most the Nyquist frequency " + std::to_string(o.sample_rate() / 2));
  o.channels(positive(r, "channels", o.channels()));
  o.conv_layers(positive(r, "conv_layers", o.conv_layers()));
  o.kernel(positive(r, "kernel", o.kernel()));
  if (o.kernel() % 2 == 0) r.fail("kernel", "expected an odd kernel size, got " + std::to_string(o.kernel()));
  o.dropout(probability(r, "dropout", o.dropout()));
  // wav2vec2 (modules/wav2vec2.h): converted weights are required unless random init is explicit.
  weights = r.get<std::string>("wav2vec2_weights", weights);
  o.wav2vec2_init(r.choice("wav2vec2_init", o.wav2vec2_init(), {"weights", "random"}));
  Wav2Vec2Options w = o.wav2vec2();
  w.mask_time_prob(probability(r, "wav2vec2_mask_time_prob", w.mask_time_prob()));
  w.layerdrop(probability(r, "wav2vec2_layerdrop", w.layerdrop()));
  o.wav2vec2(w);
  if (o.kind() == "wav2vec2" && o.wav2vec2_init() == "weights" && weights.empty())
    r.fail(
        "wav2vec2_weights",
        "kind wav2vec2 needs converted weights (scripts/convert_wav2vec2.py makes them from a Hugging Face "
        "or torchaudio checkpoint), or an explicit wav2vec2_init: random");
  if (o.kind() != "wav2vec2" && !weights.empty())
    r.fail("wav2vec2_weights", "only used with kind: wav2vec2, but kind is " + o.kind());
  r.finish();
  return o;
}

FaceFormerOptions faceformer_from(ConfigReader& r) {
  using namespace baseline_config_detail;  // NOLINT: function scope
  FaceFormerOptions o;
  const std::string preset = r.choice("preset", "none", {"none", "vocaset", "biwi"});
  if (preset == "vocaset") o.d_model(64).period(30);
  if (preset == "biwi") o.d_model(128).period(25);
  read_decoder_sizes(r, o);
  o.teacher_forcing(r.get<bool>("teacher_forcing", o.teacher_forcing()));
  r.finish();
  return o;
}

CodeTalkerOptions codetalker_from(ConfigReader& r) {
  using namespace baseline_config_detail;  // NOLINT: function scope
  CodeTalkerOptions o;
  const std::string preset = r.choice("preset", "none", {"none", "vocaset", "biwi"});
  if (preset == "vocaset") o.d_model(1024).layers(6).period(30);
  if (preset == "biwi") o.d_model(1024).layers(12).period(25);
  read_decoder_sizes(r, o);
  o.motion_weight(non_negative(r, "motion_weight", o.motion_weight()));
  o.reg_weight(non_negative(r, "reg_weight", o.reg_weight()));
  r.finish();
  return o;
}

FaceFormerOptions faceformer_options(const ModelConfig& c, int64_t motion_dim, int64_t subjects) {
  FaceFormerOptions o = c.faceformer;
  o.frontend = c.frontend;
  o.motion_dim(motion_dim).subjects(std::max<int64_t>(subjects, 1));
  return o;
}

CodeTalkerOptions codetalker_options(const ModelConfig& c, const VqVaeOptions& stage1, int64_t subjects) {
  CodeTalkerOptions o = c.codetalker;
  o.frontend = c.frontend;
  o.vqvae = stage1;
  o.subjects(std::max<int64_t>(subjects, 1));
  return o;
}

}  // namespace phonemenet
