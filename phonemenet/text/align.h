#pragma once
/// Forced alignment without an acoustic model, the way aeneas syncs text and audio: the transcript
/// is spoken by flite voices, whose phone boundaries are known; the MFCCs of that speech and of the
/// recording are aligned by dynamic time warping; each boundary is carried across the warping path.
///
///   ForcedAlignment a = align_transcript(samples, "Hello there.", AlignOptions(), "take.wav");
///   write_textgrid("take.TextGrid", timing_textgrid(a.timing));   // MFA's words/phones layout (g2p.h)
///
/// Features: white dither at −70 dBFS (fixed seed), pre-emphasis 0.97, 40 HTK mel bands (60–7600 Hz)
/// from 25 ms Hann frames every 10 ms, log, DCT-II → c0..c5 and their deltas (±2 frames), each
/// dimension normalised to zero mean and unit variance over the utterance; c0 and its delta (level:
/// speech against silence) then weigh 3×. Only the coarse envelope is kept because the voices share
/// it; higher coefficients carry the speaker and measured worse. DTW: symmetric steps (diagonal 2·d,
/// horizontal and vertical d) inside a Sakoe–Chiba band around the diagonal, Euclidean d. Several
/// reference voices: each is warped on its own and every boundary is the median of their mapped times.
/// Match cost, per voice: the mean distance along the path over the recording's speech frames,
/// divided by the same for that voice's speech played backwards (same sounds, wrong order); the mean
/// over the voices is ~0.82 for a matching transcript and ~0.98 for another sentence.
/// Accuracy (cross-voice, randomly time-warped flite speech) and the refusal threshold are measured by
/// `phonemenet bench align`; docs/alignment.md has the figures.
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "phonemenet/text/g2p.h"

namespace phonemenet {

struct AlignOptions {
  /// flite voices that speak the transcript (flite_voices()); boundaries are their median.
  std::vector<std::string> voices = {"kal16", "rms", "slt"};
  /// A transcript whose match cost (see above) exceeds this does not match the audio (refused; see
  /// docs/alignment.md for the measured costs of matching and mismatched pairs). 0 = never refuse.
  double max_cost = 0.93;
  /// ... or whose boundaries the voices place further apart than this (seconds, the median over the
  /// boundaries; refused too unless max_cost is 0).
  double max_disagreement = 0.1;
  /// Half-width of the DTW band in seconds, at least; the band also covers the length difference
  /// and a quarter of the longer signal, up to `max_band_seconds`.
  double band_seconds = 1.0;
  double max_band_seconds = 60.0;
  /// Recordings whose loudest 25 ms frame is below this level (dBFS) are silence (refused).
  double silence_dbfs = -55.0;
};

struct ForcedAlignment {
  /// The transcript's words and phones timed on the recording: phones contiguous from 0 to
  /// `total_seconds` (= the recording's length), pauses as "sil"; frames at 30 fps.
  G2pResult timing;
  double cost = 0;            ///< match cost (see above): mean over the voices, 1 = no better than chance
  double disagreement = 0;    ///< seconds: the median over boundaries of how far apart the voices put it
  double speech_seconds = 0;  ///< recording frames above the silence level, in seconds
  double peak_dbfs = 0;       ///< level of the loudest 25 ms frame
  std::vector<std::string> voices;  ///< the voices whose boundaries were used
  std::vector<double> voice_costs;  ///< per voice, as `cost`
};

/// MFCC + delta features [T, 24] float32 of mono 16 kHz samples [N] (see the file comment), CMVN
/// applied. T = 1 + N / 160.
torch::Tensor alignment_features(const torch::Tensor& samples);

/// Aligns `transcript` (UTF-8, any text text_to_phones reads) to `samples` [N] (or [1, N]) float32
/// mono at 16 kHz. `name` labels errors. Throws DataError for: non-finite samples, a recording
/// shorter than 0.1 s, silence (naming the peak level), a transcript that flite cannot read, a
/// recording more than 4× longer or shorter than the spoken transcript, and a transcript that does not
/// match (naming the alignment cost and the threshold); ConfigError for bad options.
ForcedAlignment align_transcript(const torch::Tensor& samples, const std::string& transcript,
                                 const AlignOptions& options = {}, const std::string& name = "<audio>");

/// A randomly time-warped copy of speech, for the alignment benchmark and tests: the playback speed
/// varies smoothly (three random sinusoids in log-speed, 0.2–1.2 Hz) between about 1/`max_speed` and
/// `max_speed` (> 1), samples read by linear interpolation (the pitch moves with the speed). The timing
/// is mapped through the same warp, so it stays the truth. `seed` fixes the warp.
struct WarpedSpeech {
  torch::Tensor samples;  ///< [1, N'] float32, 16 kHz
  G2pResult timing;
};
WarpedSpeech time_warp(const torch::Tensor& samples, const G2pResult& timing, double max_speed,
                       uint64_t seed);

}  // namespace phonemenet
