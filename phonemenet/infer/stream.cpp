// Streaming text to ARKit frames (see stream.h).
#include "phonemenet/infer/stream.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <thread>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/text/speech.h"

namespace phonemenet {

TextStreamer::TextStreamer(const LoadedRun& run, StreamOptions options)
    : run_(run), options_(std::move(options)) {
  if (!run_.rig) throw DataError(run_.dir + ": the run has no rig to solve ARKit weights with");
  const auto& present = run_.rig->present();
  if (std::none_of(present.begin(), present.end(), [](bool b) { return b; }))
    throw DataError(
        run_.dir + ": the rig " + quote(run_.rig->name()) +
        " has no ARKit shapes, so there are no weights to stream (a vocaset run: use synthesize)");
  if (options_.synthesis.samples() != 1) throw DataError("stream: one sample per sentence (samples = 1)");
  if (options_.subject_name.empty()) {
    options_.subject_name = options_.synthesis.subject().empty()
                                ? (run_.subjects.empty() ? "PhonemeNet" : run_.subjects.front())
                                : options_.synthesis.subject();
  }
  ArkitSolveOptions per_frame = options_.solve;
  per_frame.smoothing = 0;
  frame_solver_ = std::make_unique<ArkitSolver>(*run_.rig, per_frame);
  sentence_solver_ = std::make_unique<ArkitSolver>(*run_.rig, options_.solve);
  if (options_.warm_up) {
    SynthesisOptions so = options_.synthesis;
    so.on_frame([this](int64_t, const torch::Tensor& d) {
      frame_solver_->solve(d.to(torch::kCPU, torch::kFloat).reshape({1, -1}), false);
    });
    const SynthesisResult r = synthesize_text(run_, "Hello there.", so);
    if (!r.streamed) sentence_solver_->solve(r.deltas[0]);
  }
}

SentenceReport TextStreamer::stream(const std::string& text,
                                    const std::function<void(const StreamedFrame&)>& emit,
                                    const std::function<void(const G2pResult&)>& on_timing) {
  using clock = std::chrono::steady_clock;
  const auto arrived = clock::now();
  SentenceReport rep;
  rep.text = text;
  const int fps = run_.fps;
  const auto frame_period =
      std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(1.0 / fps));
  clock::time_point base{};
  int64_t t = 0;
  double slept = 0;  // seconds waiting for frame slots
  // Frame t of this sentence: paced at its slot (after the previous sentence, or when the first frame
  // is ready), numbered on from the stream's count.
  auto hand_out = [&](const float* w) {
    if (t == 0) {
      base = std::max(started_ ? next_slot_ : clock::time_point{}, clock::now());
      started_ = true;
    }
    const auto slot = base + t * frame_period;
    if (options_.pace) {
      const auto before = clock::now();
      std::this_thread::sleep_until(slot);
      slept += std::chrono::duration<double>(clock::now() - before).count();
    }
    StreamedFrame f;
    f.frame = next_frame_;
    f.sentence = sentences_;
    f.seconds = static_cast<double>(next_frame_) / fps;
    f.index = t;
    f.slot = slot;
    f.packet.device_id = options_.device_id;
    f.packet.subject = options_.subject_name;
    f.packet.frame = static_cast<int32_t>(next_frame_);
    f.packet.rate_numerator = fps;
    f.packet.rate_denominator = 1;
    for (int k = 0; k < kArkitCount; ++k) f.packet.values[static_cast<size_t>(k)] = w[k];
    emit(f);
    const auto now = clock::now();
    if (t == 0) rep.first_frame_ms = 1000 * std::chrono::duration<double>(now - arrived).count();
    if (options_.pace && now > slot + frame_period) ++rep.late_frames;
    ++next_frame_;
    ++t;
  };
  // A causal decoder's frames are final as they are made: each goes out at once, solved on its own
  // (no temporal smoothing, which would need the frames after it).
  SynthesisOptions so = options_.synthesis;
  if (on_timing) so.on_timing(on_timing);
  double residual2 = 0;
  so.on_frame([&](int64_t, const torch::Tensor& d) {
    const ArkitSolveResult one =
        frame_solver_->solve(d.to(torch::kCPU, torch::kFloat).reshape({1, -1}), false);
    residual2 += one.rms_error * one.rms_error;
    hand_out(one.weights.contiguous().data_ptr<float>());
  });
  const SynthesisResult r = synthesize_text(run_, text, so);
  rep.streamed = r.streamed;
  rep.frames = r.deltas.size(1);
  rep.timing = r.timing;
  if (r.streamed) {
    rep.arkit_residual_rms = rep.frames > 0 ? std::sqrt(residual2 / static_cast<double>(rep.frames)) : 0.0;
  } else {
    const ArkitSolveResult solved = sentence_solver_->solve(r.deltas[0]);
    rep.arkit_residual_rms = solved.rms_error;
    const torch::Tensor w = solved.weights.contiguous();
    for (int64_t k = 0; k < rep.frames; ++k) hand_out(w.data_ptr<float>() + k * kArkitCount);
  }
  rep.compute_seconds = std::max(0.0, std::chrono::duration<double>(clock::now() - arrived).count() - slept);
  rep.real_time_factor = rep.frames > 0 ? rep.compute_seconds / (static_cast<double>(rep.frames) / fps) : 0.0;
  next_slot_ = base + rep.frames * frame_period;
  ++sentences_;
  return rep;
}

StreamSpeech::StreamSpeech(int64_t fps, bool collect) : fps_(fps), collect_(collect) {
  if (fps <= 0) throw DataError("stream: the run's frame rate must be positive, got " + std::to_string(fps));
}

int64_t StreamSpeech::samples_for(int64_t frames) const {
  // Overflow-safe for any stream shorter than 2^63 / 16000 frames (over 18,000 years at 30 fps).
  const int64_t rate = kSpeechSampleRate;
  return (frames_ + frames) * rate / fps_ - frames_ * rate / fps_;
}

std::vector<float> StreamSpeech::clip(const G2pResult& timing) const {
  int64_t frames = 0;
  for (int64_t f : timing.frames) frames += f;
  const Audio spoken = synthesize_speech(timing);
  const int64_t n = samples_for(frames);
  const torch::Tensor x = spoken.samples.contiguous();
  const float* p = x.data_ptr<float>();
  const int64_t have = x.size(1);
  std::vector<float> out(static_cast<size_t>(n), 0.0f);
  std::copy(p, p + std::min(n, have), out.begin());
  return out;
}

void StreamSpeech::append(const std::vector<float>& clip, int64_t frames) {
  if (collect_) {
    const int64_t n = samples_for(frames);
    if (static_cast<int64_t>(clip.size()) != n)
      throw DataError("stream: a clip of " + std::to_string(clip.size()) + " samples for " +
                      std::to_string(frames) + " frame(s) that span " + std::to_string(n));
    samples_.insert(samples_.end(), clip.begin(), clip.end());
  }
  frames_ += frames;
}

void StreamSpeech::append_silence(int64_t frames) {
  if (collect_) samples_.resize(samples_.size() + static_cast<size_t>(samples_for(frames)), 0.0f);
  frames_ += frames;
}

Audio StreamSpeech::audio() const {
  if (!collect_) throw DataError("stream: the speech was not collected");
  Audio out;
  out.sample_rate = kSpeechSampleRate;
  out.samples = torch::from_blob(const_cast<float*>(samples_.data()),
                                 {1, static_cast<int64_t>(samples_.size())}, torch::kFloat32)
                    .clone();
  return out;
}

nlohmann::json sentence_report_json(const SentenceReport& r) {
  return {{"text", r.text},
          {"frames", r.frames},
          {"first_frame_ms", r.first_frame_ms},
          {"streamed", r.streamed},
          {"compute_seconds", r.compute_seconds},
          {"real_time_factor", r.real_time_factor},
          {"late_frames", r.late_frames},
          {"arkit_residual_rms", r.arkit_residual_rms}};
}

nlohmann::json sound_report_json(const SoundStats& st, std::string* warning) {
  const double ms = st.sample_rate > 0 ? 1000.0 / static_cast<double>(st.sample_rate) : 0.0;
  const double max_late_ms = static_cast<double>(st.max_late_samples) * ms;
  if (warning)
    *warning = st.underruns > 0 || max_late_ms > 40
                   ? std::to_string(st.underruns) + " underrun(s), up to " +
                         std::to_string(static_cast<int64_t>(std::lround(max_late_ms))) +
                         " ms of a sentence's start dropped to stay in sync"
                   : std::string();
  return {{"device", st.device},
          {"clips", st.clips},
          {"samples", st.samples_queued},
          {"samples_played", st.samples_played},
          {"late_samples", st.late_samples},
          {"max_late_ms", max_late_ms},
          {"underruns", st.underruns}};
}

}  // namespace phonemenet
