#pragma once
/// Streaming text to ARKit frames (`phonemenet stream`): each sentence is animated as `synthesize`
/// does, solved to ARKit weights with the rig (the `csv` export's solve), and handed out frame by
/// frame, paced at the run's frame rate, as Live Link Face packets (formats/livelink.h).
///
///   TextStreamer s(run, StreamOptions());
///   s.stream("Hello there.", [&](const StreamedFrame& f) { udp.send(encode_livelink_packet(f.packet)); });
///
/// Frame numbers continue across sentences; a sentence that is ready before the previous one has
/// finished playing starts right after it, otherwise when its first frame is ready.
///
/// With the paper's non-causal VQ decoder a sentence is generated whole before its first frame (time
/// to first frame = its generation time; SentenceReport::first_frame_ms), and the weights are the
/// `csv` export's exactly. With a causal decoder (model.vqvae.causal) and a sentence within
/// data.max_frames, each frame goes out as the exact loop makes it (`streamed`), solved on its own
/// (the export's temporal smoothing would need the later frames); its deltas are `synthesize`'s.
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/core/sound.h"
#include "phonemenet/export/arkit_solve.h"
#include "phonemenet/formats/livelink.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/infer/synthesize.h"

namespace phonemenet {

struct StreamOptions {
  SynthesisOptions synthesis;  ///< one sample (samples must be 1)
  ArkitSolveOptions solve = ExportOptions().solve;
  bool pace = true;          ///< emit frame k at its slot (start + k / fps); false: as fast as possible
  std::string subject_name;  ///< Live Link subject ("" = the run's subject, or "PhonemeNet")
  std::string device_id = "phonemenet";
  /// Animate a short sentence once at construction (results dropped), so that the first sentence
  /// that arrives does not pay for the first pass through every operator (151 → ~60 ms to its first
  /// frame at paper sizes). Outputs do not change: each sentence seeds its own generator.
  bool warm_up = true;
};

struct StreamedFrame {
  int64_t frame = 0;     ///< stream frame number
  int64_t sentence = 0;  ///< 0-based sentence count
  double seconds = 0;    ///< stream time: frame / fps
  int64_t index = 0;     ///< frame of its sentence (0 = the sentence's first)
  /// When the frame is due (paced): the sentence's first frame's slot + index / fps. A caller that
  /// plays the speech starts the sentence's audio at the slot of index 0 (`stream --play`).
  std::chrono::steady_clock::time_point slot{};
  LiveLinkPacket packet;  ///< the 52 weights (Apple order) and zero head/eye rotations
};

struct SentenceReport {
  std::string text;
  int64_t frames = 0;
  double first_frame_ms = 0;    ///< from stream() being called to the first frame handed out
  double compute_seconds = 0;   ///< G2P + model + solve (time spent waiting for frame slots left out)
  double real_time_factor = 0;  ///< compute_seconds / the sentence's seconds
  int64_t late_frames = 0;      ///< paced frames handed out more than one frame after their slot
  double arkit_residual_rms = 0;
  bool streamed = false;  ///< frames went out as they were made (causal decoder), not after the sentence
  G2pResult timing;       ///< the sentence's phones and words at the run's fps (frames sum to `frames`)
};

class TextStreamer {
 public:
  /// DataError when the run's rig has no ARKit shapes (a vocaset run) or samples != 1.
  TextStreamer(const LoadedRun& run, StreamOptions options);
  /// Streams one sentence through `emit` (called in frame order, on this thread). DataError from G2P.
  /// `on_timing`, when given, is called once with the sentence's phone timing before its first frame
  /// (to synthesise its speech); its time counts towards the first frame's latency.
  SentenceReport stream(const std::string& text, const std::function<void(const StreamedFrame&)>& emit,
                        const std::function<void(const G2pResult&)>& on_timing = nullptr);
  int64_t frames_sent() const { return next_frame_; }
  /// The options as resolved (subject_name filled in from the run when it was empty).
  const StreamOptions& options() const { return options_; }

 private:
  const LoadedRun& run_;
  StreamOptions options_;
  std::unique_ptr<ArkitSolver> frame_solver_;     ///< the per-frame solve (no smoothing), prepared once
  std::unique_ptr<ArkitSolver> sentence_solver_;  ///< the whole-sentence solve (options.solve)
  int64_t next_frame_ = 0, sentences_ = 0;
  std::chrono::steady_clock::time_point next_slot_{};
  bool started_ = false;
};

/// The speech of a stream, frame for frame (`stream --wav` and `--play`): sentence k's audio covers
/// exactly its frames (flite speaking the timing the frames were made from), so sample n sounds with
/// stream frame n * fps / 16000. Frame and sample counts are integers throughout: the samples of frames
/// [a, b) are floor(b * 16000 / fps) - floor(a * 16000 / fps), so no drift accumulates.
///
///   StreamSpeech speech(run.fps, /*collect=*/true);
///   const std::vector<float> clip = speech.clip(report.timing);   // the next sentence's samples
///   speech.append(clip, report.frames);                           // or append_silence(frames)
///   write_wav(path, speech.audio());
class StreamSpeech {
 public:
  /// `collect`: keep the samples (for audio()); false only counts frames (`--play` without `--wav`).
  StreamSpeech(int64_t fps, bool collect);
  /// The samples of the next `timing`'s frames: flite's speech of it, cut or padded with silence to
  /// exactly the samples those frames span after what was appended so far.
  std::vector<float> clip(const G2pResult& timing) const;
  /// Appends the next `frames` frames: `clip` (from clip(), of exactly their samples) when collecting.
  void append(const std::vector<float>& clip, int64_t frames);
  /// Appends `frames` frames of silence (the frames of a sentence that failed after some went out).
  void append_silence(int64_t frames);
  int64_t frames() const { return frames_; }
  /// Mono, 16 kHz: every sample appended (collect must be true).
  Audio audio() const;

 private:
  int64_t samples_for(int64_t frames) const;
  int64_t fps_;
  bool collect_;
  int64_t frames_ = 0;
  std::vector<float> samples_;
};

/// One sentence's line of the `stream` summary (timing and quality of what was streamed).
nlohmann::json sentence_report_json(const SentenceReport& r);
/// The `play` entry of the `stream --play` summary; `warning` is set when the device ran dry or a
/// sentence's start was dropped by more than 40 ms to stay in sync (the caller logs it).
nlohmann::json sound_report_json(const SoundStats& st, std::string* warning);

}  // namespace phonemenet
