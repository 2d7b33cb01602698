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
#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>

#include "phonemenet/export/arkit_solve.h"
#include "phonemenet/formats/livelink.h"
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

}  // namespace phonemenet
