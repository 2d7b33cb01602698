#pragma once
/// The articulation model of the synthetic corpus: timed ARPAbet phones -> 52 ARKit weights.
///
/// Model (Cohen & Massaro style coarticulation, plus subject style and noise):
///
/// 1. Viseme targets. Every phone (39 ARPAbet base phones and "sil") has a target value for the
///    ARKit shapes it controls and a dominance triple (magnitude alpha, anticipatory rate
///    theta_a, carry-over rate theta_c in 1/s). The table is the embedded data file
///    datasets/synthetic/visemes.tsv (see parse_viseme_table). Shapes a phone does not name are
///    "unspecified": they pull toward 0 with dominance alpha * unspecified_dominance, so they
///    inherit the values of the neighbours (the lip rounding of "oo" spreads over the K of "cool").
///    Diphthongs carry two targets ("onset | offset"), each owning half of the phone.
/// 2. Dominance. Segment s (a phone or half a diphthong) with visual centre c_s dominates
///    shape k at time t with D_sk(t) = alpha_sk * exp(-theta * |t - c_s|), theta = theta_a before
///    the centre and theta_c after it. The visual centre is the acoustic centre moved earlier by
///    min(anticipation, 0.3 * duration): lips lead the audio by a few tens of ms, and the centre
///    stays inside the phone. Bilabials (P B M) have a large alpha and fast rates so lip closure
///    is reached inside every bilabial even between open vowels.
/// 3. Blend. w_k(t) = sum_s D_sk(t) * T_sk / (sum_s D_sk(t) + 1e-6): each shape is the
///    dominance-weighted mean of the targets of the segments around t.
/// 4. Subject style (SubjectStyle): targets are scaled by articulation_gain and the jaw /
///    rounding / spread gains, and by a fixed per-subject factor exp(idiosyncrasy * N(0,1)) for
///    each (phone, shape) pair drawn from viseme_seed (each subject realises each phone its own
///    way; lip closure of P/B/M is exempt); a resting pose is added (lips_parted, brow_rest,
///    eye_rest, mouth_shift; the lip parting fades during bilabial closure); stressed vowels (stress 1) are
///    10% stronger, unstressed (0) 15% weaker; tension closes the jaw a little, sharpens the dominance rates
///    (less coarticulation) and adds a lip-press baseline; a habitual smile (smile > 0: mouthSmile,
///    cheekSquint, a little eyeSquint) or frown (smile < 0: mouthFrown, mouthShrugLower,
///    browDown) is added, faded while the lips are rounded; left shapes are scaled by
///    (1 + asymmetry) and right shapes by (1 - asymmetry); stressed vowels raise the brows by a
///    raised-cosine pulse of amplitude brow_activity; blinks arrive as a Poisson process of
///    blink_rate per minute (at least 0.8 s apart) with a natural profile (fast close ~70 ms,
///    short hold, slower opening ~150 ms, a slight squint, the two lids a frame apart at most);
///    the eyes move together between fixations of 0.4-2 s (40 ms saccades, eyeLookIn/Out/Up/Down
///    up to gaze_range).
/// 5. Noise. Smooth noise (cubic interpolation of Gaussian knots every 0.25 s) of standard
///    deviation `noise` on the mouth, jaw, cheek and brow shapes, then clamp to [0, 1].
/// The per-subject parts (3, 4 and the habitual timing in corpus_writer.h) are fixed for a
/// subject; only the jitter, blinks, brow pulse amplitudes, gaze and noise change between two takes
/// of the same sentence, so two subjects differ more than two takes of one subject.
///
/// Everything is deterministic: randomness comes from SynthRng seeded by the caller, never
/// from torch's global generator.
#include <torch/types.h>

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "phonemenet/core/rng.h"

namespace phonemenet::synth {

/// The corpus generator's random numbers: the portable SplitMix64 of core/rng.h (uniform and
/// normal draws identical on every platform); derive_seed() there gives independent streams.
using SynthRng = ::phonemenet::SplitMix64;
using ::phonemenet::derive_seed;

/// One segment of a viseme row: target weights (52, canonical order) and which shapes it names.
struct VisemeTarget {
  std::array<float, 52> weights{};   ///< target values in [0, 1]
  std::array<bool, 52> specified{};  ///< the row names this shape
};

/// One row of the viseme table.
struct Viseme {
  std::string phone;                  ///< ARPAbet base phone ("AA", "P") or "sil"
  double dominance = 1;               ///< alpha (> 0)
  double anticipation_rate = 15;      ///< theta_a, 1/s (> 0)
  double carryover_rate = 15;         ///< theta_c, 1/s (> 0)
  std::vector<VisemeTarget> targets;  ///< 1 target, or 2 for diphthongs (onset, offset)
};

/// The phone -> viseme table.
class VisemeTable {
 public:
  /// Row of a phone with or without stress ("AH0" -> row "AH"); "sil", "sp", "spn" and ""
  /// give the "sil" row. DataError naming the phone when absent.
  const Viseme& find(const std::string& phone) const;
  const std::vector<Viseme>& rows() const { return rows_; }
  void add(Viseme row);

 private:
  std::vector<Viseme> rows_;
};

/// Parses the viseme table text (`name` is used in messages). Format: UTF-8 text, `#` starts a
/// comment line, blank lines ignored; one row per phone, fields separated by whitespace:
///   PHONE  DOMINANCE  ANTICIPATION_RATE  CARRYOVER_RATE  shape=value ... [| shape=value ...]
/// Shape names are ARKit names (any spelling arkit_index accepts); a name without Left/Right
/// whose Left and Right forms exist sets both ("mouthPress=0.5"). `|` separates the onset and
/// offset targets of a diphthong. Every one of the 39 ARPAbet phones and "sil" must appear
/// exactly once. FormatError "name:line: ..." quoting the offending field for unknown phones or
/// shapes, duplicates, non-numeric or non-positive dominance/rates, values outside [0, 1],
/// and missing phones (line 0).
VisemeTable parse_viseme_table(const std::string& text, const std::string& name);

/// The embedded table datasets/synthetic/visemes.tsv (parsed once).
const VisemeTable& default_viseme_table();

/// Per-subject style parameters (written to subjects.yaml). Ranges are those
/// sample_subject_style draws from.
struct SubjectStyle {
  std::string id;                  ///< "S01"
  double speaking_rate = 1.0;      ///< G2pOptions::speaking_rate (>1 faster), 0.82..1.22
  double vowel_length = 1.0;       ///< factor on vowel durations (habitual), 0.8..1.25
  double consonant_length = 1.0;   ///< factor on consonant durations (habitual), 0.85..1.15
  double phone_jitter = 0.06;      ///< sd of log phone-duration factors per utterance, 0.03..0.09
  double pause_scale = 1.0;        ///< factor on pause lengths at punctuation, 0.6..1.6
  double articulation_gain = 1.0;  ///< factor on all targets except lip closure, 0.75..1.25
  double jaw_gain = 1.0;           ///< extra factor on jawOpen / mouthLowerDown, 0.8..1.2
  double rounding_gain = 1.0;      ///< extra factor on mouthPucker / mouthFunnel, 0.75..1.3
  double spread_gain = 1.0;        ///< extra factor on mouthStretch / mouthSmile targets, 0.75..1.3
  double smile = 0.0;              ///< habitual smile (> 0) or frown (< 0), -0.25..0.3
  double asymmetry = 0.0;          ///< L/R gain difference, -0.25..0.25
  double brow_activity = 0.2;      ///< brow raise on stressed vowels, 0..0.45
  double blink_rate = 15;          ///< blinks per minute, 8..26
  double tension = 0.3;            ///< 0..1: less jaw, crisper transitions, pressed lips
  double anticipation = 0.04;      ///< lips lead the audio by this many seconds, 0.015..0.065
  double lips_parted = 0.0;        ///< resting jaw/lip opening (jawOpen, mouthLowerDown), 0..0.08
  double brow_rest = 0.0;          ///< resting brows: > 0 raised (browInnerUp), < 0 lowered, -0.15..0.2
  double eye_rest = 0.0;           ///< resting eyes: > 0 wide (eyeWide), < 0 narrowed (eyeSquint), -0.2..0.2
  double mouth_shift = 0.0;    ///< habitual lateral mouth offset: > 0 mouthLeft, < 0 mouthRight, -0.12..0.12
  double idiosyncrasy = 0.2;   ///< sd of the log factors on this subject's viseme targets, 0.1..0.3
  uint64_t viseme_seed = 0;    ///< seed of those factors (one factor per table row and shape)
  double gaze_range = 0.1;     ///< amplitude of eye-gaze fixations (eyeLook*), 0.04..0.2
  double lead_silence = 0.25;  ///< habitual silence before speech onset, seconds, 0.15..0.35
  double noise = 0.008;        ///< sd of the smooth noise, 0.003..0.012
};

/// Draws a subject's style from `seed` (ranges in SubjectStyle), values rounded to 4 decimals
/// (so the values written to subjects.yaml are exactly the ones used).
SubjectStyle sample_subject_style(const std::string& id, uint64_t seed);

/// A phone with its time span (seconds). `phone` is stressed ARPAbet ("AH0") or "sil".
struct TimedPhone {
  std::string phone;
  double start = 0, end = 0;
};

/// Global model constants (not per subject).
struct ArticulationOptions {
  /// Output frame rate (frames are sampled at t = i / fps).
  double fps = 60;
  /// Dominance factor for shapes a phone does not name.
  double unspecified_dominance = 0.12;
  /// Knot spacing of the smooth noise, seconds.
  double noise_knot_spacing = 0.25;
};

/// Animates a phone sequence for one subject.
///   phones: contiguous or not, in time order, covering [0, duration] (gaps are treated as
///   silence by the blend's normalisation); num_frames frames at options.fps.
///   Returns weights [num_frames, 52] float32 in [0, 1], canonical ARKit order (arkit_names()).
/// `noise_seed` drives blinks, brow pulse amplitudes and noise; the same inputs give
/// bit-identical output. DataError for unknown phones or non-increasing times.
torch::Tensor articulate(const std::vector<TimedPhone>& phones, int64_t num_frames, const SubjectStyle& style,
                         uint64_t noise_seed, const VisemeTable& table = default_viseme_table(),
                         const ArticulationOptions& options = {});

}  // namespace phonemenet::synth
