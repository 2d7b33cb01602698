#pragma once
/// The articulation model of the synthetic corpus: timed ARPAbet phones -> 52 ARKit weights.
///
/// Model (Cohen & Massaro style coarticulation for the lip and jaw shapes, plus a bilabial closure
/// model, subject style, eye and brow events and idle motion). Measured against real Live Link Face
/// captures with scripts/corpus_stats.py (issue 18; the numbers are in datasets/synthetic/README.md).
///
/// 1. Viseme targets. Every phone (39 ARPAbet base phones and "sil") has a target value for the
///    ARKit shapes it controls and a dominance triple (magnitude alpha, anticipatory rate
///    theta_a, carry-over rate theta_c in 1/s). The table is the embedded data file
///    datasets/synthetic/visemes.tsv (see parse_viseme_table). Shapes a phone does not name are
///    "unspecified": they pull toward 0 with dominance alpha * unspecified_dominance, so they
///    inherit the values of the neighbours (the lip rounding of "oo" spreads over the K of "cool").
///    A named shape may carry its own dominance factor (`jawOpen=0.09@0.4`: consonants set the jaw
///    only weakly, so the jaw holds the vowels' poses). Diphthongs carry two targets
///    ("onset | offset"), each owning half of the phone.
/// 2. Dominance. Segment s (a phone or half a diphthong) with visual centre c_s dominates
///    shape k at time t with D_sk(t) = alpha_s * f_sk * exp(-theta * |t - c_s|), theta = theta_a before
///    the centre and theta_c after it. The visual centre is the acoustic centre moved earlier by
///    min(anticipation, 0.3 * duration).
/// 3. Blend. w_k(t) = sum_s D_sk(t) * T_sk / (sum_s D_sk(t) + 1e-6). Stressed vowels (stress 1) are
///    10% stronger (jaw 15%), unstressed (0) 15% weaker (jaw 30%). The jaw has its own dynamics:
///    faster dominance decay (jaw_rate_scale), stressed vowels dominate it (x1.5) and unstressed ones
///    barely (x0.3), and a play operator of half width jaw_hold makes it hold a pose until the
///    articulation pushes it further (real captures: median |d jawOpen| per 30 Hz frame ~0.008).
/// 4. Bilabial closure (P B M). A closure level L(t) in [0, 1] is 1 from the acoustic closure
///    (moved earlier by min(anticipation / 2, duration / 4)) to 10 ms before the release, with
///    smooth ramps of at most 70 ms before and 50 ms after that never reach the centre of the
///    neighbouring phones (no shut lips in the vowel of "book"). Under L the jaw rises to at most
///    0.08, the shapes that part the lips (lowerDown, upperUp, funnel, shrugUpper, noseSneer,
///    tongueOut) give way, the lips press (0.1 + 0.22 * tension) and roll in a little, and
///    mouthClose takes the value that brings the inner lips together -- never more than jawOpen. In
///    open speech mouthClose is a share of the jaw (mouth_close_ratio, more while rounded), so
///    mouthClose <= jawOpen on every frame and the two correlate, as in real captures. The lip
///    contact is computed with a linear inner-lip gap model measured on ICT-FaceKit (the gap of
///    landmarks 62/66 per unit of each shape); a final guard keeps that gap >= -1 mm on every frame
///    by reducing mouthClose and then the other closing shapes.
/// 5. Subject style (SubjectStyle): targets are scaled by articulation_gain and the jaw /
///    rounding / spread gains, and by a fixed per-subject factor exp(idiosyncrasy * N(0,1)) for
///    each (phone, shape) pair drawn from viseme_seed; a resting pose is added (lips_parted,
///    brow_rest, eye_rest, mouth_shift); tension closes the jaw a little, sharpens the dominance
///    rates and presses the lips harder at closures; a mild habitual smile (mouthSmile,
///    cheekSquint, a little eyeSquint) or frown (mouthFrown, mouthShrugLower, browDown), faded while
///    the lips are rounded; left shapes are scaled by (1 + asymmetry), right ones by (1 - asymmetry).
/// 6. Events. Brow raises are sparse emphasis events: a Poisson number (brow_rate per minute) per
///    take, each on a stressed vowel (rise 0.15 s, plateau 0.12-0.45 s, fall 0.35 s, amplitude
///    brow_activity, eyes widen a little). Blinks are a stationary renewal process with
///    log-normal intervals (mean 60 / blink_rate s, at least 0.25 s) and a natural profile (fast
///    close ~70 ms, short hold, slower opening ~150 ms, slight squint, the lids a few ms apart).
///    Gaze holds log-normal fixations (mean `fixation` s; 65% near the listener, 35% averted up to
///    1.6 * gaze_range) around a habitual gaze centre (slightly lowered), joined by 40 ms saccades,
///    with a small drift;
///    eye_rotations() turns the eyeLook weights into the LLF eye rotation columns.
/// 7. Noise and idle motion. Smooth noise (Catmull-Rom through Gaussian knots every 0.25 s) of sd
///    `noise` on the articulated face shapes, and idle motion of sd 0.6 * `idle_motion` on a
///    habitual (per-subject) offset of 0-3 * `idle_motion` on the channels real captures move all the time
///    (eyeWide/Squint, jaw left/right/forward, mouthLeft/Right, dimples, frowns, shrugs, rolls, brows,
///    cheekSquint, noseSneer, ...); then clamp to [0, 1].
/// The per-subject parts (5 and the habitual timing in corpus_writer.h) are fixed for a subject;
/// only the jitter, events, gaze fixations and noise change between two takes of the same sentence,
/// so two subjects differ more than two takes of one subject -- unless the corpus asks for style
/// variation per take (vary_take_style), which redraws a few of the style fields for every take.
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
  std::array<float, 52> dominance =
      unit_factors();  ///< per-shape dominance factor (`shape=v@f`), 1 by default

  static std::array<float, 52> unit_factors() {
    std::array<float, 52> a{};
    a.fill(1.0f);
    return a;
  }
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
///   PHONE  DOMINANCE  ANTICIPATION_RATE  CARRYOVER_RATE  shape=value[@factor] ... [| shape=value ...]
/// Shape names are ARKit names (any spelling arkit_index accepts); a name without Left/Right
/// whose Left and Right forms exist sets both ("mouthPress=0.5"). `|` separates the onset and
/// offset targets of a diphthong. `@factor` (> 0) multiplies the row's dominance for that shape. Every one of
/// the 39 ARPAbet phones and "sil" must appear exactly once. FormatError "name:line: ..." quoting the
/// offending field for unknown phones or shapes, duplicates, non-numeric or non-positive dominance/rates,
/// values outside [0, 1], and missing phones (line 0).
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
  double rounding_gain = 1.0;      ///< extra factor on mouthPucker / mouthFunnel, 0.8..1.15
  double spread_gain = 1.0;        ///< extra factor on mouthStretch / mouthSmile targets, 0.75..1.3
  double smile = 0.0;              ///< mild habitual smile (> 0) or frown (< 0), -0.1..0.12
  double asymmetry = 0.0;          ///< L/R gain difference, -0.25..0.25
  double brow_activity = 0.25;     ///< amplitude of an emphasis brow raise, 0.15..0.4
  double blink_rate = 12;          ///< blinks per minute (mean of the renewal process), 7..19
  double tension = 0.3;            ///< 0..1: less jaw, crisper transitions, pressed lips
  double anticipation = 0.04;      ///< lips lead the audio by this many seconds, 0.015..0.065
  double lips_parted = 0.0;        ///< resting jaw opening (jawOpen), 0..0.05
  double brow_rest = 0.0;          ///< resting brows: > 0 raised (browInnerUp), < 0 lowered, -0.1..0.12
  double eye_rest = 0.0;       ///< resting eyes: > 0 wide (eyeWide), < 0 narrowed (eyeSquint), -0.12..0.12
  double mouth_shift = 0.0;    ///< habitual lateral mouth offset: > 0 mouthLeft, < 0 mouthRight, -0.08..0.08
  double idiosyncrasy = 0.2;   ///< sd of the log factors on this subject's viseme targets, 0.1..0.3
  uint64_t viseme_seed = 0;    ///< seed of those factors (one factor per table row and shape)
  double gaze_range = 0.1;     ///< sd of eye-gaze fixations (eyeLook* weights), 0.08..0.22
  double lead_silence = 0.25;  ///< habitual silence before speech onset, seconds, 0.15..0.35
  double noise = 0.005;        ///< sd of the smooth noise on the articulated shapes, 0.003..0.008
  double brow_rate = 5;        ///< emphasis brow raises per minute, 2..10
  double mouth_close_ratio = 0.2;  ///< mouthClose / jawOpen in open speech (lips lag the jaw), 0.1..0.3
  double idle_motion = 0.02;  ///< sd of the idle motion on the channels captures always move, 0.015..0.03
  double fixation = 1.0;      ///< mean gaze fixation, seconds, 0.6..1.6
};

/// Draws a subject's style from `seed` (ranges in SubjectStyle), values rounded to 4 decimals
/// (so the values written to subjects.yaml are exactly the ones used).
SubjectStyle sample_subject_style(const std::string& id, uint64_t seed);

/// Within-subject style variation per take (`data synth --take-variation V`). A take's style is the
/// subject's style with these fields drawn again around the subject's own value:
///   articulation_gain (energy), jaw_gain, spread_gain, smile, brow_rest, brow_activity.
/// Each field gets value = subject value + V * sd * N(0, 1), sd = (hi - lo) / sqrt(12), the standard
/// deviation of a uniform draw over the field's between-subject range [lo, hi] (the range
/// SubjectStyle documents), so V = 1 spreads the takes of one subject about as widely as
/// sample_subject_style spreads subjects. The result is clamped to [lo, hi] (a take never leaves
/// the range a subject may have) and rounded to 4 decimals; every clamped draw is named in
/// TakeStyle::clamped and counted in corpus.yaml (take_style_clamped), never dropped silently.
/// Clamping pulls the takes of a subject near an edge of a range toward the inside, so their mean
/// moves a little toward the centre (with V = 1 and the subject at the edge: by ~0.4 sd).
/// V = 0 returns the subject's style unchanged and draws nothing (the output is bit-identical to
/// a generator without the option).
struct TakeStyleField {
  const char* name;              ///< the SubjectStyle field (and its key in corpus.yaml)
  double SubjectStyle::*member;  ///< the field itself
  double lo, hi;                 ///< its documented range, the clamp bounds
};

/// The varied fields, in draw order.
const std::vector<TakeStyleField>& take_style_fields();

/// One take's style and what the draw clamped.
struct TakeStyle {
  SubjectStyle style;                ///< the subject's style with the take's fields
  std::vector<std::string> clamped;  ///< names of the fields whose draw left [lo, hi] (clamped)
};

/// The style of one take of `subject`, drawn with `seed` (see TakeStyleField). ConfigError
/// naming take_variation and its value when it is negative, NaN or infinite.
TakeStyle vary_take_style(const SubjectStyle& subject, double take_variation, uint64_t seed);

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
  /// Factor on the dominance rates of jawOpen (> 1: the jaw holds poses and moves between them).
  double jaw_rate_scale = 1.6;
  /// Half width of the jaw's play operator: the jaw holds until the blended target moves it more than this.
  double jaw_hold = 0.03;
  /// Knot spacing of the smooth noise, seconds.
  double noise_knot_spacing = 0.25;
};

/// Animates a phone sequence for one subject.
///   phones: contiguous or not, in time order, covering [0, duration] (gaps are treated as
///   silence by the blend's normalisation); num_frames frames at options.fps.
///   Returns weights [num_frames, 52] float32 in [0, 1], canonical ARKit order (arkit_names()).
/// `noise_seed` drives blinks, brow pulse amplitudes and noise; the same inputs give
/// bit-identical output. DataError for unknown phones or non-increasing times.
/// The model's inner-lip gap in cm (ICT-FaceKit scale: landmark 62 minus landmark 66 in y, the rig
/// applied linearly; 0.076 at rest, < 0 where the lips would pass through each other) of weights
/// [T, 52]: [T] float64. The closure model seals the lips to 0 and keeps this >= -0.1 on every frame.
torch::Tensor inner_lip_gap(const torch::Tensor& weights);

/// LLF rotation columns per unit of eyeLook weight (rotation units as in Live Link Face exports,
/// where the eyes reach about +-0.2): yaw = kEyeYawPerWeight * (toward the subject's left - toward
/// the right), pitch = kEyePitchPerWeight * (up - down).
constexpr double kEyeYawPerWeight = 0.8;
constexpr double kEyePitchPerWeight = 0.6;

/// The 9 LLF rotation columns (llf_rotation_names() order) of weights [T, 52]: head yaw, pitch,
/// roll 0 (no head motion), eye yaw/pitch from the eyeLook weights (above), eye roll 0.
/// Returns [T, 9] float32. DataError for another shape.
torch::Tensor eye_rotations(const torch::Tensor& weights);

torch::Tensor articulate(const std::vector<TimedPhone>& phones, int64_t num_frames, const SubjectStyle& style,
                         uint64_t noise_seed, const VisemeTable& table = default_viseme_table(),
                         const ArticulationOptions& options = {});

}  // namespace phonemenet::synth
