// Streaming text to ARKit frames (see stream.h).
#include "phonemenet/infer/stream.h"

#include <torch/torch.h>

#include <algorithm>
#include <thread>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"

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
}

SentenceReport TextStreamer::stream(const std::string& text,
                                    const std::function<void(const StreamedFrame&)>& emit) {
  using clock = std::chrono::steady_clock;
  const auto arrived = clock::now();
  SentenceReport rep;
  rep.text = text;
  const SynthesisResult r = synthesize_text(run_, text, options_.synthesis);
  const torch::Tensor deltas = r.deltas[0];
  const ArkitSolveResult solved = solve_arkit_weights(deltas, *run_.rig, options_.solve);
  rep.arkit_residual_rms = solved.rms_error;
  const torch::Tensor w = solved.weights.contiguous();
  const auto ready = clock::now();
  rep.compute_seconds = std::chrono::duration<double>(ready - arrived).count();
  rep.frames = w.size(0);
  const int fps = run_.fps;
  rep.real_time_factor = rep.frames > 0 ? rep.compute_seconds / (static_cast<double>(rep.frames) / fps) : 0.0;
  const auto frame_period =
      std::chrono::duration_cast<clock::duration>(std::chrono::duration<double>(1.0 / fps));
  if (!started_ || next_slot_ < ready) next_slot_ = ready;  // play right after the previous sentence, or now
  started_ = true;
  const float* data = w.data_ptr<float>();
  for (int64_t t = 0; t < rep.frames; ++t) {
    const auto slot = next_slot_ + t * frame_period;
    if (options_.pace) std::this_thread::sleep_until(slot);
    StreamedFrame f;
    f.frame = next_frame_;
    f.sentence = sentences_;
    f.seconds = static_cast<double>(next_frame_) / fps;
    f.packet.device_id = options_.device_id;
    f.packet.subject = options_.subject_name;
    f.packet.frame = static_cast<int32_t>(next_frame_);
    f.packet.rate_numerator = fps;
    f.packet.rate_denominator = 1;
    for (int k = 0; k < kArkitCount; ++k) f.packet.values[static_cast<size_t>(k)] = data[t * kArkitCount + k];
    emit(f);
    const auto now = clock::now();
    if (t == 0) rep.first_frame_ms = 1000 * std::chrono::duration<double>(now - arrived).count();
    if (options_.pace && now > slot + frame_period) ++rep.late_frames;
    ++next_frame_;
  }
  next_slot_ += rep.frames * frame_period;
  ++sentences_;
  return rep;
}

}  // namespace phonemenet
