#include "datasets/synthetic/articulation.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>
#include <sstream>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"

namespace phonemenet::synth {

namespace articulation_detail {

constexpr double kPi = 3.14159265358979323846;

/// "AH0" -> "AH"; silence spellings -> "sil".
std::string viseme_key(const std::string& phone) {
  std::string p = phone;
  if (!p.empty() && p.back() >= '0' && p.back() <= '9') p.pop_back();
  const std::string lower = to_lower(p);
  if (lower.empty() || lower == "sil" || lower == "sp" || lower == "spn" || lower == "pau") return "sil";
  return to_upper(p);
}

int stress_digit(const std::string& phone) {
  if (!phone.empty() && phone.back() >= '0' && phone.back() <= '2') return phone.back() - '0';
  return -1;
}

const std::vector<std::string>& required_phones() {
  static const std::vector<std::string> phones = {
      "AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F",
      "G",  "HH", "IH", "IY", "JH", "K",  "L", "M",  "N", "NG", "OW", "OY", "P",  "R",
      "S",  "SH", "T",  "TH", "UH", "UW", "V", "W",  "Y", "Z",  "ZH", "sil"};
  return phones;
}

double parse_number(const std::string& field, const std::string& name, int64_t line,
                    const std::string& what) {
  size_t used = 0;
  double v = 0;
  try {
    v = std::stod(field, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != field.size() || !std::isfinite(v)) {
    throw FormatError(name, line, what + ": expected a number, got " + quote(field));
  }
  return v;
}

/// Canonical indices a table shape name sets: itself, or its Left and Right forms.
std::vector<int> shape_indices(const std::string& shape) {
  int i = arkit_index(shape);
  if (i >= 0) return {i};
  int l = arkit_index(shape + "Left"), r = arkit_index(shape + "Right");
  if (l >= 0 && r >= 0) return {l, r};
  return {};
}

/// Catmull-Rom interpolation through knots spaced `spacing` seconds apart, knot 0 at -spacing.
double smooth_noise(const std::vector<double>& knots, double t, double spacing) {
  double u = t / spacing + 1.0;
  int64_t i = static_cast<int64_t>(std::floor(u));
  double f = u - static_cast<double>(i);
  auto k = [&](int64_t j) { return knots[static_cast<size_t>(std::clamp<int64_t>(j, 0, knots.size() - 1))]; };
  double p0 = k(i - 1), p1 = k(i), p2 = k(i + 1), p3 = k(i + 2);
  return 0.5 * ((2 * p1) + (-p0 + p2) * f + (2 * p0 - 5 * p1 + 4 * p2 - p3) * f * f +
                (-p0 + 3 * p1 - 3 * p2 + p3) * f * f * f);
}

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

/// Eyelid closure of a blink `tau` seconds after its start (0 outside the blink).
double blink_profile(double tau) {
  constexpr double kClose = 0.07, kHold = 0.03, kOpen = 0.15;
  if (tau < 0 || tau > kClose + kHold + kOpen) return 0;
  if (tau < kClose) return smoothstep(tau / kClose);
  if (tau < kClose + kHold) return 1;
  return 1 - smoothstep((tau - kClose - kHold) / kOpen);
}

double round4(double x) {
  return std::round(x * 1e4) / 1e4;
}

/// Canonical index of an ARKit name (logic_error for a typo in this file).
int shape_index(const char* n) {
  int i = arkit_index(n);
  if (i < 0) throw std::logic_error(std::string("unknown ARKit name ") + n);
  return i;
}

/// Raised ramp 0 -> 1 over [a, b] (a step at b when the span is empty).
double ramp(double t, double a, double b) {
  if (b - a <= 1e-9) return t >= b ? 1.0 : 0.0;
  return smoothstep((t - a) / (b - a));
}

struct Segment {
  double centre = 0;  // visual centre, seconds
  double alpha = 1, theta_a = 15, theta_c = 15;
  double gain = 1;  // stress factor
  double jaw_gain = 1;
  double jaw_dominance = 1;  // stressed vowels lead the jaw, unstressed ones barely move it
  const VisemeTarget* target = nullptr;
  const std::array<float, 52>* factors = nullptr;  // subject's per-shape factors for this row
};

/// One bilabial closure: closed on [closed0, closed1], ramps from ramp0 and until ramp1.
struct Closure {
  double ramp0, closed0, closed1, ramp1;
};

/// A brow raise: onset, plateau end, amplitude.
struct BrowRaise {
  double start, hold_end, amp;
};

struct Blink {
  double start, amp, right_delay;
};

struct Fixation {
  double start, x, y;
};

/// Inner-lip gap model (cm): gap = kLipGapRest + sum_k kLipGap[k] * w_k, measured on ICT-FaceKit
/// (landmarks 62 and 66 of vertex_indices.json, y of the upper minus y of the lower inner lip, each
/// target at weight 1; browInnerUp and cheekPuff drive both halves). scripts/corpus_stats.py
/// measures the same quantity from the OBJs.
constexpr double kLipGapRest = 0.0763;
const std::array<double, 52>& lip_gap_coefficients() {
  static const std::array<double, 52> c = [] {
    std::array<double, 52> a{};
    const std::vector<std::pair<const char*, double>> v = {
        {"jawOpen", 3.276},           {"mouthClose", -3.894},        {"mouthFunnel", 1.373},
        {"mouthPucker", -0.052},      {"mouthLowerDownLeft", 0.338}, {"mouthLowerDownRight", 0.338},
        {"mouthUpperUpLeft", 0.355},  {"mouthUpperUpRight", 0.355},  {"mouthPressLeft", -0.127},
        {"mouthPressRight", -0.127},  {"mouthRollLower", -0.375},    {"mouthRollUpper", 0.182},
        {"mouthShrugLower", -0.687},  {"mouthShrugUpper", 0.526},    {"noseSneerLeft", 0.311},
        {"noseSneerRight", 0.311},    {"jawForward", 0.129},         {"cheekPuff", -0.044},
        {"cheekSquintLeft", 0.019},   {"cheekSquintRight", 0.019},   {"mouthDimpleLeft", -0.036},
        {"mouthDimpleRight", -0.036}, {"mouthLeft", -0.066},         {"mouthRight", -0.066},
        {"jawLeft", -0.023},          {"jawRight", -0.023},          {"mouthFrownLeft", -0.012},
        {"mouthFrownRight", -0.012},  {"mouthStretchLeft", -0.015},  {"mouthStretchRight", -0.015}};
    for (const auto& [n, x] : v) a[static_cast<size_t>(shape_index(n))] = x;
    return a;
  }();
  return c;
}

double lip_gap(const std::array<double, 52>& w) {
  const auto& c = lip_gap_coefficients();
  double g = kLipGapRest;
  for (size_t k = 0; k < 52; ++k) g += c[k] * w[k];
  return g;
}

/// Shapes the model treats specially.
struct ShapeGroups {
  int jaw_open, mouth_close, pucker, funnel, cheek_puff, tongue;
  int smile_l, smile_r, cheek_squint_l, cheek_squint_r, eye_squint_l, eye_squint_r;
  int frown_l, frown_r, shrug_lower, brow_down_l, brow_down_r, brow_inner, brow_outer_l, brow_outer_r;
  int blink_l, blink_r, press_l, press_r, roll_lower, roll_upper;
  int eye_wide_l, eye_wide_r, mouth_left, mouth_right, jaw_left, jaw_right;
  int look_in_l, look_out_l, look_up_l, look_down_l, look_in_r, look_out_r, look_up_r, look_down_r;
  std::vector<int> jaw, rounding, spread, left, right;
  std::vector<int> opening;  // shapes that part the lips: released during a bilabial closure
  /// Smooth noise per shape: sd factor on style.noise (articulated shapes) or on style.idle_motion
  /// (shapes real captures move a little all the time), and whether it rides on an offset.
  std::array<double, 52> noise_sd{}, idle_sd{};
};

const ShapeGroups& shape_groups() {
  static const ShapeGroups g = [] {
    ShapeGroups s{};
    auto idx = shape_index;
    s.jaw_open = idx("jawOpen");
    s.mouth_close = idx("mouthClose");
    s.pucker = idx("mouthPucker");
    s.funnel = idx("mouthFunnel");
    s.cheek_puff = idx("cheekPuff");
    s.tongue = idx("tongueOut");
    s.jaw = {idx("jawOpen"), idx("mouthLowerDownLeft"), idx("mouthLowerDownRight")};
    s.rounding = {idx("mouthPucker"), idx("mouthFunnel")};
    s.spread = {idx("mouthStretchLeft"), idx("mouthStretchRight"), idx("mouthSmileLeft"),
                idx("mouthSmileRight")};
    s.opening = {idx("mouthLowerDownLeft"), idx("mouthLowerDownRight"), idx("mouthUpperUpLeft"),
                 idx("mouthUpperUpRight"),  idx("mouthFunnel"),         idx("mouthShrugUpper"),
                 idx("tongueOut"),          idx("noseSneerLeft"),       idx("noseSneerRight")};
    s.smile_l = idx("mouthSmileLeft");
    s.smile_r = idx("mouthSmileRight");
    s.cheek_squint_l = idx("cheekSquintLeft");
    s.cheek_squint_r = idx("cheekSquintRight");
    s.eye_squint_l = idx("eyeSquintLeft");
    s.eye_squint_r = idx("eyeSquintRight");
    s.frown_l = idx("mouthFrownLeft");
    s.frown_r = idx("mouthFrownRight");
    s.shrug_lower = idx("mouthShrugLower");
    s.brow_down_l = idx("browDownLeft");
    s.brow_down_r = idx("browDownRight");
    s.brow_inner = idx("browInnerUp");
    s.brow_outer_l = idx("browOuterUpLeft");
    s.brow_outer_r = idx("browOuterUpRight");
    s.blink_l = idx("eyeBlinkLeft");
    s.blink_r = idx("eyeBlinkRight");
    s.press_l = idx("mouthPressLeft");
    s.press_r = idx("mouthPressRight");
    s.roll_lower = idx("mouthRollLower");
    s.roll_upper = idx("mouthRollUpper");
    s.eye_wide_l = idx("eyeWideLeft");
    s.eye_wide_r = idx("eyeWideRight");
    s.mouth_left = idx("mouthLeft");
    s.mouth_right = idx("mouthRight");
    s.jaw_left = idx("jawLeft");
    s.jaw_right = idx("jawRight");
    s.look_in_l = idx("eyeLookInLeft");
    s.look_out_l = idx("eyeLookOutLeft");
    s.look_up_l = idx("eyeLookUpLeft");
    s.look_down_l = idx("eyeLookDownLeft");
    s.look_in_r = idx("eyeLookInRight");
    s.look_out_r = idx("eyeLookOutRight");
    s.look_up_r = idx("eyeLookUpRight");
    s.look_down_r = idx("eyeLookDownRight");
    const auto& names = arkit_names();
    for (int i = 0; i < kArkitCount; ++i) {
      const std::string& n = names[static_cast<size_t>(i)];
      bool face = i >= idx("jawForward") && i <= idx("noseSneerRight");  // jaw, mouth, brows, cheeks, nose
      auto ends_with = [&](const std::string& suffix) {
        return n.size() > suffix.size() && n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0;
      };
      if (face && ends_with("Left")) s.left.push_back(i);
      if (face && ends_with("Right")) s.right.push_back(i);
      if (face) s.noise_sd[static_cast<size_t>(i)] = 1;
    }
    s.noise_sd[static_cast<size_t>(s.mouth_close)] = 0;  // follows the jaw
    s.noise_sd[static_cast<size_t>(s.cheek_puff)] = 0;
    // Idle motion: the channels real captures move a little on every frame.
    for (const char* n : {"eyeWideLeft",        "eyeWideRight",
                          "eyeSquintLeft",      "eyeSquintRight",
                          "jawForward",         "jawLeft",
                          "jawRight",           "mouthLeft",
                          "mouthRight",         "mouthDimpleLeft",
                          "mouthDimpleRight",   "mouthFrownLeft",
                          "mouthFrownRight",    "mouthShrugLower",
                          "mouthShrugUpper",    "mouthRollUpper",
                          "mouthRollLower",     "mouthStretchLeft",
                          "mouthStretchRight",  "mouthSmileLeft",
                          "mouthSmileRight",    "browDownLeft",
                          "browDownRight",      "browInnerUp",
                          "browOuterUpLeft",    "browOuterUpRight",
                          "cheekSquintLeft",    "cheekSquintRight",
                          "noseSneerLeft",      "noseSneerRight",
                          "mouthUpperUpLeft",   "mouthUpperUpRight",
                          "mouthLowerDownLeft", "mouthLowerDownRight",
                          "mouthPucker",        "mouthFunnel"}) {
      s.idle_sd[static_cast<size_t>(idx(n))] = 1;
    }
    for (const char* n : {"eyeBlinkLeft", "eyeBlinkRight", "mouthPressLeft", "mouthPressRight"})
      s.idle_sd[static_cast<size_t>(idx(n))] = 0.6;
    return s;
  }();
  return g;
}

/// Blink start times: a stationary renewal process (log-normal intervals of mean 60 / rate seconds,
/// at least 0.25 s apart) run from 30 s before the take, so a take sees the subject's own rate.
std::vector<double> blink_times(double rate_per_min, double duration, SynthRng& rng) {
  std::vector<double> out;
  if (!(rate_per_min > 0)) return out;
  constexpr double kSigma = 0.65;
  const double mean = 60.0 / rate_per_min;
  const double mu = std::log(mean) - 0.5 * kSigma * kSigma;
  for (double t = -30.0; t < duration;) {
    t += std::max(0.25, std::exp(mu + kSigma * rng.normal()));
    if (t > -0.3 && t < duration) out.push_back(t);
  }
  return out;
}

}  // namespace articulation_detail

// ---------------------------------------------------------------------------------------------
// Viseme table

const Viseme& VisemeTable::find(const std::string& phone) const {
  std::string key = articulation_detail::viseme_key(phone);
  for (const Viseme& v : rows_) {
    if (v.phone == key) return v;
  }
  throw DataError("viseme table: no row for phone " + quote(phone));
}

void VisemeTable::add(Viseme row) {
  rows_.push_back(std::move(row));
}

VisemeTable parse_viseme_table(const std::string& text, const std::string& name) {
  using namespace articulation_detail;  // NOLINT: function scope only
  VisemeTable table;
  std::map<std::string, int64_t> seen;
  std::istringstream in(text);
  std::string line;
  int64_t line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::istringstream ls(line);
    std::vector<std::string> fields;
    std::string f;
    while (ls >> f) fields.push_back(f);
    if (fields.empty() || fields[0][0] == '#') continue;
    if (fields.size() < 5) {
      throw FormatError(
          name, line_no,
          "expected 'phone dominance anticipation_rate carryover_rate shape=value...', got " + quote(line));
    }
    const std::string& phone = fields[0];
    const auto& req = required_phones();
    if (std::find(req.begin(), req.end(), phone) == req.end()) {
      throw FormatError(name, line_no,
                        "unknown phone " + quote(phone) + " (expected an ARPAbet base phone or 'sil')");
    }
    if (seen.count(phone)) {
      throw FormatError(
          name, line_no,
          "duplicate phone " + quote(phone) + " (first on line " + std::to_string(seen[phone]) + ")");
    }
    seen[phone] = line_no;
    Viseme v;
    v.phone = phone;
    v.dominance = parse_number(fields[1], name, line_no, "dominance");
    v.anticipation_rate = parse_number(fields[2], name, line_no, "anticipation_rate");
    v.carryover_rate = parse_number(fields[3], name, line_no, "carryover_rate");
    if (v.dominance <= 0) throw FormatError(name, line_no, "dominance must be > 0, got " + quote(fields[1]));
    if (v.anticipation_rate <= 0) {
      throw FormatError(name, line_no, "anticipation_rate must be > 0, got " + quote(fields[2]));
    }
    if (v.carryover_rate <= 0)
      throw FormatError(name, line_no, "carryover_rate must be > 0, got " + quote(fields[3]));
    v.targets.emplace_back();
    for (size_t i = 4; i < fields.size(); ++i) {
      if (fields[i] == "|") {
        if (v.targets.size() == 2) throw FormatError(name, line_no, "more than two targets (a second '|')");
        v.targets.emplace_back();
        continue;
      }
      size_t eq = fields[i].find('=');
      if (eq == std::string::npos || eq == 0) {
        throw FormatError(name, line_no, "expected shape=value, got " + quote(fields[i]));
      }
      std::string shape = fields[i].substr(0, eq);
      std::vector<int> idx = shape_indices(shape);
      if (idx.empty()) throw FormatError(name, line_no, "unknown ARKit shape " + quote(shape));
      std::string value_text = fields[i].substr(eq + 1);
      double factor = 1;
      size_t at = value_text.find('@');
      if (at != std::string::npos) {
        factor = parse_number(value_text.substr(at + 1), name, line_no, "dominance factor of " + shape);
        if (factor <= 0) {
          throw FormatError(name, line_no,
                            "dominance factor of " + shape + " must be > 0, got " + quote(fields[i]));
        }
        value_text = value_text.substr(0, at);
      }
      double value = parse_number(value_text, name, line_no, "value of " + shape);
      if (value < 0 || value > 1) {
        throw FormatError(name, line_no, "value of " + shape + " must be in [0, 1], got " + quote(fields[i]));
      }
      for (int k : idx) {
        v.targets.back().weights[static_cast<size_t>(k)] = static_cast<float>(value);
        v.targets.back().specified[static_cast<size_t>(k)] = true;
        v.targets.back().dominance[static_cast<size_t>(k)] = static_cast<float>(factor);
      }
    }
    table.add(std::move(v));
  }
  for (const std::string& p : required_phones()) {
    if (!seen.count(p)) throw FormatError(name, 0, "no row for phone " + quote(p));
  }
  return table;
}

const VisemeTable& default_viseme_table() {
  static const VisemeTable table = [] {
    const std::string name = "datasets/synthetic/visemes.tsv";
    return parse_viseme_table(std::string(resource(name)), name);
  }();
  return table;
}

// ---------------------------------------------------------------------------------------------
// Subject style

SubjectStyle sample_subject_style(const std::string& id, uint64_t seed) {
  using articulation_detail::round4;
  SynthRng rng(seed);
  SubjectStyle s;
  s.id = id;
  s.speaking_rate = round4(rng.uniform(0.82, 1.22));
  s.phone_jitter = round4(rng.uniform(0.03, 0.09));
  s.pause_scale = round4(rng.uniform(0.6, 1.6));
  s.articulation_gain = round4(rng.uniform(0.75, 1.25));
  s.jaw_gain = round4(rng.uniform(0.8, 1.2));
  s.rounding_gain = round4(rng.uniform(0.8, 1.15));
  s.spread_gain = round4(rng.uniform(0.75, 1.3));
  double kind = rng.uniform();
  double amount = rng.uniform();
  if (kind < 0.35) {
    s.smile = round4(0.03 + 0.09 * amount);  // smiler
  } else if (kind < 0.6) {
    s.smile = round4(-0.03 - 0.07 * amount);  // frowner
  } else {
    s.smile = round4(-0.02 + 0.04 * amount);  // neutral
  }
  s.asymmetry = round4(rng.uniform(-0.25, 0.25));
  s.brow_activity = round4(rng.uniform(0.15, 0.4));
  s.blink_rate = round4(rng.uniform(7, 19));
  s.tension = round4(rng.uniform(0.0, 1.0));
  s.anticipation = round4(rng.uniform(0.015, 0.065));
  s.noise = round4(rng.uniform(0.003, 0.008));
  s.vowel_length = round4(rng.uniform(0.8, 1.25));
  s.consonant_length = round4(rng.uniform(0.85, 1.15));
  s.lips_parted = round4(rng.uniform(0.0, 0.05));
  s.brow_rest = round4(rng.uniform(-0.1, 0.12));
  s.eye_rest = round4(rng.uniform(-0.12, 0.12));
  s.mouth_shift = round4(rng.uniform(-0.08, 0.08));
  s.idiosyncrasy = round4(rng.uniform(0.1, 0.3));
  s.lead_silence = round4(rng.uniform(0.15, 0.35));
  s.gaze_range = round4(rng.uniform(0.08, 0.22));
  s.viseme_seed = rng.next() >> 12;  // 52 bits: exact in YAML readers that use doubles
  s.brow_rate = round4(rng.uniform(2, 10));
  s.mouth_close_ratio = round4(rng.uniform(0.1, 0.3));
  s.idle_motion = round4(rng.uniform(0.015, 0.03));
  s.fixation = round4(rng.uniform(0.6, 1.6));
  return s;
}

const std::vector<TakeStyleField>& take_style_fields() {
  static const std::vector<TakeStyleField> fields = {
      {"articulation_gain", &SubjectStyle::articulation_gain, 0.75, 1.25},
      {"jaw_gain", &SubjectStyle::jaw_gain, 0.8, 1.2},
      {"spread_gain", &SubjectStyle::spread_gain, 0.75, 1.3},
      {"smile", &SubjectStyle::smile, -0.1, 0.12},
      {"brow_rest", &SubjectStyle::brow_rest, -0.1, 0.12},
      {"brow_activity", &SubjectStyle::brow_activity, 0.15, 0.4},
  };
  return fields;
}

TakeStyle vary_take_style(const SubjectStyle& subject, double take_variation, uint64_t seed) {
  using articulation_detail::round4;
  if (!std::isfinite(take_variation) || take_variation < 0) {
    std::ostringstream v;
    v << take_variation;
    throw ConfigError("synth: take_variation must be a finite number >= 0, got " + v.str());
  }
  TakeStyle t;
  t.style = subject;
  if (take_variation == 0) return t;
  SynthRng rng(seed);
  for (const TakeStyleField& f : take_style_fields()) {
    const double sd = (f.hi - f.lo) / std::sqrt(12.0);
    double v = subject.*f.member + take_variation * sd * rng.normal();
    if (v < f.lo || v > f.hi) {
      v = std::clamp(v, f.lo, f.hi);
      t.clamped.emplace_back(f.name);
    }
    t.style.*f.member = std::clamp(round4(v), f.lo, f.hi);
  }
  return t;
}

// ---------------------------------------------------------------------------------------------
// The model, by job: the subject's gains and factors, the take's speech plan (segments, closures)
// and face plan (idle levels, brow raises, blinks, gaze, noise), then per frame: the blend of the
// segments, the jaw's hold, habits, brows, noise, the bilabial seal, blinks, gaze and the limits.

namespace articulation_detail {

using Weights = std::array<double, 52>;
constexpr size_t ix(int k) {
  return static_cast<size_t>(k);
}

/// Per-shape target gains of this subject.
Weights subject_gains(const SubjectStyle& style, const ShapeGroups& g) {
  Weights gain{};
  gain.fill(style.articulation_gain);
  for (int k : g.jaw) gain[ix(k)] = style.articulation_gain * style.jaw_gain * (1 - 0.25 * style.tension);
  // Rounding reads on the rig for every subject: articulation_gain only partly scales it.
  for (int k : g.rounding) gain[ix(k)] = (0.6 + 0.4 * style.articulation_gain) * style.rounding_gain;
  for (int k : g.spread) gain[ix(k)] = style.articulation_gain * style.spread_gain;
  return gain;
}

/// This subject's fixed factors on each (table row, shape) target.
std::vector<std::array<float, 52>> subject_factors(const SubjectStyle& style, const VisemeTable& table) {
  std::vector<std::array<float, 52>> idio(table.rows().size());
  for (size_t r = 0; r < idio.size(); ++r) {
    SynthRng row_rng(derive_seed(style.viseme_seed, {static_cast<uint64_t>(r)}));
    for (size_t k = 0; k < 52; ++k) {
      double f = std::exp(style.idiosyncrasy * row_rng.normal());
      idio[r][k] = static_cast<float>(std::clamp(f, 0.5, 2.0));
    }
  }
  return idio;
}

/// The phones as coarticulation segments (diphthongs split in two halves), bilabial closures and
/// the centres of the stressed vowels (where brow raises land).
struct SpeechPlan {
  std::vector<Segment> segs;
  std::vector<Closure> closures;
  std::vector<double> stressed_centres;
};

SpeechPlan plan_speech(const std::vector<TimedPhone>& phones, const SubjectStyle& style,
                       const VisemeTable& table, const std::vector<std::array<float, 52>>& idio) {
  const double theta_scale = 1 + 0.5 * style.tension;
  SpeechPlan plan;
  double prev_start = -1e300;
  for (size_t pi = 0; pi < phones.size(); ++pi) {
    const TimedPhone& p = phones[pi];
    if (!(p.end >= p.start) || p.start < prev_start || !std::isfinite(p.start) || !std::isfinite(p.end)) {
      throw DataError("articulate: phone " + quote(p.phone) + " has a bad time span [" +
                      std::to_string(p.start) + ", " + std::to_string(p.end) + "]");
    }
    prev_start = p.start;
    const Viseme& v = table.find(p.phone);
    const size_t row = static_cast<size_t>(&v - table.rows().data());
    const double dur = p.end - p.start;
    const int stress = stress_digit(p.phone);
    if (stress == 1) plan.stressed_centres.push_back(0.5 * (p.start + p.end));
    const double stress_gain = stress == 1 ? 1.1 : stress == 0 ? 0.85 : 1.0;
    const double stress_jaw = stress == 1 ? 1.15 : stress == 0 ? 0.7 : 1.0;
    const double jaw_dominance = stress == 1 ? 1.5 : stress == 0 ? 0.3 : stress == 2 ? 0.8 : 1.0;
    const double lead = std::min(style.anticipation, 0.3 * dur);
    const size_t n = v.targets.size();
    const double part = dur / static_cast<double>(n);
    for (size_t i = 0; i < n; ++i) {
      Segment s;
      s.centre = p.start + part * (static_cast<double>(i) + 0.5) - lead;
      s.alpha = v.dominance;
      s.theta_a = v.anticipation_rate * theta_scale;
      s.theta_c = v.carryover_rate * theta_scale;
      s.gain = stress_gain;
      s.jaw_gain = stress_jaw;
      s.jaw_dominance = jaw_dominance;
      s.target = &v.targets[i];
      s.factors = &idio[row];
      plan.segs.push_back(s);
    }
    if (v.phone == "P" || v.phone == "B" || v.phone == "M") {
      // Lips meet at the acoustic closure (a little earlier, at most a quarter of the phone) and part
      // at the release; the ramps never reach the centres of the neighbouring phones.
      const double shift = std::min(0.5 * style.anticipation, 0.25 * dur);
      Closure c;
      c.closed0 = p.start - shift;
      c.closed1 = std::max(c.closed0, p.end - shift - 0.01);
      const double prev_c = pi > 0 ? 0.5 * (phones[pi - 1].start + phones[pi - 1].end) : -1e9;
      const double next_c = pi + 1 < phones.size() ? 0.5 * (phones[pi + 1].start + phones[pi + 1].end) : 1e9;
      c.ramp0 = std::min(c.closed0, std::max(c.closed0 - 0.07, prev_c + 0.3 * (c.closed0 - prev_c)));
      c.ramp1 = std::max(c.closed1, std::min(c.closed1 + 0.05, next_c - 0.3 * (next_c - c.closed1)));
      plan.closures.push_back(c);
    }
  }
  return plan;
}

/// What the face does besides speaking in one take: the subject's habitual idle levels, brow raises,
/// blinks, gaze fixations and the knots of the smooth noise.
struct FacePlan {
  Weights idle_offset{};
  std::vector<BrowRaise> brows;
  std::vector<Blink> blinks;
  std::vector<Fixation> fixations;
  std::vector<std::vector<double>> knots;  // one row per shape, plus gaze drift x, y (rows 52, 53)
  double spacing = 0;                      // of the knots, seconds
};

FacePlan plan_face(const SubjectStyle& style, const ShapeGroups& g,
                   const std::vector<double>& stressed_centres, double duration, uint64_t noise_seed,
                   double spacing) {
  FacePlan plan;
  // Habitual (per-subject) levels of the idle channels and gaze centre, from the subject's seed.
  SynthRng habit(derive_seed(style.viseme_seed, {1000}));
  for (size_t k = 0; k < 52; ++k)
    plan.idle_offset[k] = g.idle_sd[k] * style.idle_motion * habit.uniform(0.0, 3.0);
  const double gaze_x0 = 0.4 * style.gaze_range * habit.normal();
  const double gaze_y0 = -0.3 * style.gaze_range + 0.3 * style.gaze_range * habit.normal();

  SynthRng rng(noise_seed);
  // Brow raises: sparse emphasis events (Poisson, brow_rate per minute of speech) on stressed vowels.
  {
    const double expected = style.brow_rate / 60.0 * duration;
    // Poisson count by inversion.
    double u = rng.uniform(), pk = std::exp(-expected), cum = pk;
    int count = 0;
    while (u > cum && count < 20) {
      ++count;
      pk *= expected / count;
      cum += pk;
    }
    for (int i = 0; i < count && !stressed_centres.empty(); ++i) {
      double c = stressed_centres[static_cast<size_t>(rng.next() % stressed_centres.size())];
      double hold = rng.uniform(0.12, 0.45);
      plan.brows.push_back({c - 0.15, c + hold, style.brow_activity * rng.uniform(0.7, 1.0)});
    }
  }
  // Blinks.
  for (double t : blink_times(style.blink_rate, duration, rng))
    plan.blinks.push_back({t, rng.uniform(0.85, 1.0), rng.uniform(0.0, 0.012)});
  // Gaze: fixations of log-normal length (mean style.fixation s); most near the listener, some averted.
  for (double ft = -rng.uniform(0.0, style.fixation); ft < duration;) {
    const bool averted = rng.uniform() < 0.35;
    const double r = averted ? style.gaze_range * 1.6 : style.gaze_range * 0.5;
    double x = gaze_x0 + r * rng.normal(), y = gaze_y0 + 0.6 * r * rng.normal();
    plan.fixations.push_back({ft, x, y});
    ft += std::clamp(std::exp(std::log(style.fixation) - 0.18 + 0.6 * rng.normal()), 0.15, 6.0);
  }
  // Smooth noise knots: one row per shape with an articulation or idle noise, plus gaze drift (2 rows).
  plan.spacing = spacing;
  const size_t n_knots = static_cast<size_t>(std::ceil(duration / spacing)) + 4;
  plan.knots.assign(54, std::vector<double>(n_knots));
  for (auto& row : plan.knots) {
    for (double& x : row) x = rng.normal();
  }
  return plan;
}

/// The dominance-weighted blend of the segments' targets at time t (mouthClose left at 0: it is
/// derived from the jaw and the closures).
Weights blend_segments(const std::vector<Segment>& segs, double t, const Weights& gain, const ShapeGroups& g,
                       const ArticulationOptions& options) {
  const double u = options.unspecified_dominance;
  Weights num{}, den{}, w{};
  for (const Segment& s : segs) {
    const double tau = t - s.centre;
    const double x = tau < 0 ? s.theta_a * -tau : s.theta_c * tau;
    const double d = s.alpha * std::exp(-x);
    // The jaw's dominance decays faster: it holds a pose and moves between them.
    const double d_jaw = s.alpha * s.jaw_dominance * std::exp(-options.jaw_rate_scale * x);
    if (d < 1e-9 && d_jaw < 1e-9) continue;
    const VisemeTarget& tg = *s.target;
    for (size_t k = 0; k < 52; ++k) {
      const double dd = static_cast<int>(k) == g.jaw_open ? d_jaw : d;
      if (tg.specified[k]) {
        const double dk = dd * tg.dominance[k];
        const double sg = static_cast<int>(k) == g.jaw_open ? s.jaw_gain : s.gain;
        num[k] += dk * tg.weights[k] * gain[k] * sg * (*s.factors)[k];
        den[k] += dk;
      } else {
        den[k] += dd * u;
      }
    }
  }
  for (size_t k = 0; k < 52; ++k) w[k] = num[k] / (den[k] + 1e-6);
  w[ix(g.mouth_close)] = 0;
  return w;
}

/// Bilabial closure level at t: 0 open .. 1 closed, the largest of the closures' ramps.
double closure_level(const std::vector<Closure>& closures, double t) {
  double closed = 0;
  for (const Closure& c : closures) {
    if (t < c.ramp0 || t > c.ramp1) continue;
    double l = t < c.closed0   ? ramp(t, c.ramp0, c.closed0)
               : t > c.closed1 ? 1 - ramp(t, c.closed1, c.ramp1)
                               : 1;
    closed = std::max(closed, l);
  }
  return closed;
}

/// The subject's habitual expression: smile or frown (faded while rounded), brow, eye and mouth rest.
void add_habits(Weights& w, const SubjectStyle& style, const ShapeGroups& g, double rounding) {
  if (style.smile > 0) {
    const double s = style.smile * (1 - rounding);
    w[ix(g.smile_l)] += s;
    w[ix(g.smile_r)] += s;
    w[ix(g.cheek_squint_l)] += 0.5 * s;
    w[ix(g.cheek_squint_r)] += 0.5 * s;
    w[ix(g.eye_squint_l)] += 0.15 * style.smile;
    w[ix(g.eye_squint_r)] += 0.15 * style.smile;
  } else if (style.smile < 0) {
    const double fr = -style.smile;
    w[ix(g.frown_l)] += fr * (1 - 0.5 * rounding);
    w[ix(g.frown_r)] += fr * (1 - 0.5 * rounding);
    w[ix(g.shrug_lower)] += 0.3 * fr;
    w[ix(g.brow_down_l)] += 0.3 * fr;
    w[ix(g.brow_down_r)] += 0.3 * fr;
  }
  if (style.brow_rest > 0) {
    w[ix(g.brow_inner)] += style.brow_rest;
    w[ix(g.brow_outer_l)] += 0.5 * style.brow_rest;
    w[ix(g.brow_outer_r)] += 0.5 * style.brow_rest;
  } else {
    w[ix(g.brow_down_l)] -= style.brow_rest;
    w[ix(g.brow_down_r)] -= style.brow_rest;
  }
  if (style.eye_rest > 0) {
    w[ix(g.eye_wide_l)] += style.eye_rest;
    w[ix(g.eye_wide_r)] += style.eye_rest;
  } else {
    w[ix(g.eye_squint_l)] -= style.eye_rest;
    w[ix(g.eye_squint_r)] -= style.eye_rest;
  }
  if (style.mouth_shift > 0) {
    w[ix(g.mouth_left)] += style.mouth_shift;
    w[ix(g.jaw_left)] += 0.3 * style.mouth_shift;
  } else {
    w[ix(g.mouth_right)] -= style.mouth_shift;
    w[ix(g.jaw_right)] -= 0.3 * style.mouth_shift;
  }
}

/// Brow raises (smooth rise 0.15 s, plateau, fall 0.35 s), with a little eye widening.
void add_brow_raises(Weights& w, const ShapeGroups& g, const std::vector<BrowRaise>& brows, double t) {
  double brow = 0;
  for (const BrowRaise& b : brows) {
    const double rise = ramp(t, b.start, b.start + 0.15), fall = 1 - ramp(t, b.hold_end, b.hold_end + 0.35);
    brow = std::max(brow, b.amp * std::min(rise, fall));
  }
  w[ix(g.brow_inner)] += brow;
  w[ix(g.brow_outer_l)] += 0.7 * brow;
  w[ix(g.brow_outer_r)] += 0.7 * brow;
  w[ix(g.eye_wide_l)] += 0.15 * brow;
  w[ix(g.eye_wide_r)] += 0.15 * brow;
}

/// Bilabial closure: the jaw rises, the lips seal (mouthClose with the jaw, lips pressed and rolled a
/// little, chin raised), and the shapes that part the lips give way. mouthClose elsewhere: a share
/// of the jaw opening (larger while rounded).
void seal_lips(Weights& w, const ShapeGroups& g, const SubjectStyle& style, double closed, double rounding) {
  const auto& gap_coef = lip_gap_coefficients();
  constexpr double kClosedJawMax = 0.08;  // the jaw rises to at most this during a bilabial closure
  constexpr double kSealGap = 0.0;        // target inner-lip gap of a closure (cm, ICT scale)
  const double press_amp = 0.1 + 0.22 * style.tension;
  double jaw = w[ix(g.jaw_open)];
  jaw -= closed * std::max(0.0, jaw - kClosedJawMax);
  w[ix(g.jaw_open)] = jaw;
  for (int k : g.opening) w[ix(k)] *= 1 - closed;
  w[ix(g.press_l)] += closed * press_amp * (1 + style.asymmetry);
  w[ix(g.press_r)] += closed * press_amp * (1 - style.asymmetry);
  w[ix(g.roll_lower)] += closed * (0.06 + 0.08 * style.tension);
  w[ix(g.roll_upper)] += closed * 0.04;
  w[ix(g.shrug_lower)] += closed * 0.05;
  // At a closure, the amount that brings the inner lips together, never more than the jaw.
  const double open_close = jaw * std::clamp(style.mouth_close_ratio + 0.8 * rounding, 0.0, 0.9);
  w[ix(g.mouth_close)] = 0;
  const double seal = std::clamp((lip_gap(w) - kSealGap) / -gap_coef[ix(g.mouth_close)], 0.0, jaw);
  w[ix(g.mouth_close)] = (1 - closed) * open_close + closed * seal;
}

/// Blinks (symmetric apart from a few ms of delay).
void add_blinks(Weights& w, const ShapeGroups& g, const std::vector<Blink>& blinks, double t) {
  double bl = 0, br = 0;
  for (const Blink& b : blinks) {
    bl = std::max(bl, b.amp * blink_profile(t - b.start));
    br = std::max(br, b.amp * blink_profile(t - b.start - b.right_delay));
  }
  w[ix(g.blink_l)] += bl;
  w[ix(g.blink_r)] += br;
  w[ix(g.eye_squint_l)] += 0.12 * bl;
  w[ix(g.eye_squint_r)] += 0.12 * br;
}

/// Gaze: hold the fixation (with a small drift), 40 ms saccade from the previous one.
void add_gaze(Weights& w, const ShapeGroups& g, const FacePlan& face, double t) {
  const std::vector<Fixation>& fixations = face.fixations;
  size_t fi = 0;
  while (fi + 1 < fixations.size() && fixations[fi + 1].start <= t) ++fi;
  double gx = fixations[fi].x, gy = fixations[fi].y;
  if (fi > 0) {
    const double a = smoothstep((t - fixations[fi].start) / 0.04);
    gx = fixations[fi - 1].x + a * (gx - fixations[fi - 1].x);
    gy = fixations[fi - 1].y + a * (gy - fixations[fi - 1].y);
  }
  gx += 0.012 * smooth_noise(face.knots[52], t, face.spacing);
  gy += 0.012 * smooth_noise(face.knots[53], t, face.spacing);
  if (gx > 0) {
    w[ix(g.look_out_l)] += gx;
    w[ix(g.look_in_r)] += gx;
  } else {
    w[ix(g.look_in_l)] -= gx;
    w[ix(g.look_out_r)] -= gx;
  }
  for (int k : {gy > 0 ? g.look_up_l : g.look_down_l, gy > 0 ? g.look_up_r : g.look_down_r}) {
    w[ix(k)] += std::abs(gy);
  }
}

/// Final limits: [0, 1], mouthClose <= jawOpen, and the lips never pass through each other by more
/// than 1 mm (mouthClose gives way first, then the other closing shapes).
void limit_weights(Weights& w, const ShapeGroups& g) {
  const auto& gap_coef = lip_gap_coefficients();
  constexpr double kMinGap = -0.1;
  for (size_t k = 0; k < 52; ++k) w[k] = std::clamp(w[k], 0.0, 1.0);
  w[ix(g.mouth_close)] = std::min(w[ix(g.mouth_close)], w[ix(g.jaw_open)]);
  double gap = lip_gap(w);
  if (gap < kMinGap) {
    const double dc = std::min(w[ix(g.mouth_close)], (kMinGap - gap) / -gap_coef[ix(g.mouth_close)]);
    w[ix(g.mouth_close)] -= dc;
    gap = lip_gap(w);
  }
  if (gap < kMinGap) {
    double closing = 0;  // negative contribution of the other closing shapes
    for (size_t k = 0; k < 52; ++k) {
      if (gap_coef[k] < 0 && static_cast<int>(k) != g.mouth_close) closing += gap_coef[k] * w[k];
    }
    const double keep = closing < 0 ? std::max(0.0, 1 - (kMinGap - gap) / -closing) : 1.0;
    for (size_t k = 0; k < 52; ++k) {
      if (gap_coef[k] < 0 && static_cast<int>(k) != g.mouth_close) w[k] *= keep;
    }
  }
}

}  // namespace articulation_detail

torch::Tensor articulate(const std::vector<TimedPhone>& phones, int64_t num_frames, const SubjectStyle& style,
                         uint64_t noise_seed, const VisemeTable& table, const ArticulationOptions& options) {
  using namespace articulation_detail;  // NOLINT: function scope only
  if (num_frames < 1)
    throw DataError("articulate: num_frames must be >= 1, got " + std::to_string(num_frames));
  if (!(options.fps > 0)) throw DataError("articulate: fps must be > 0");
  const ShapeGroups& g = shape_groups();
  const double fps = options.fps;
  const Weights gain = subject_gains(style, g);
  const std::vector<std::array<float, 52>> idio = subject_factors(style, table);
  const SpeechPlan speech = plan_speech(phones, style, table, idio);
  const double duration = static_cast<double>(num_frames) / fps;
  const FacePlan face =
      plan_face(style, g, speech.stressed_centres, duration, noise_seed, options.noise_knot_spacing);

  torch::Tensor out = torch::zeros({num_frames, kArkitCount}, torch::kFloat32);
  float* o = out.data_ptr<float>();
  double jaw_held = 0;
  for (int64_t f = 0; f < num_frames; ++f) {
    const double t = static_cast<double>(f) / fps;
    Weights w = blend_segments(speech.segs, t, gain, g, options);
    // The jaw holds a pose until the articulation pushes it more than jaw_hold away (a play
    // operator: rate independent, small wobbles of the blend do not move the jaw).
    jaw_held = f == 0 ? w[ix(g.jaw_open)]
                      : std::clamp(jaw_held, w[ix(g.jaw_open)] - options.jaw_hold,
                                   w[ix(g.jaw_open)] + options.jaw_hold);
    w[ix(g.jaw_open)] = jaw_held;
    const double closed = closure_level(speech.closures, t);
    // Resting lip parting (gives way to closure); the rounding fades the habits and the spread.
    w[ix(g.jaw_open)] += style.lips_parted * (1 - closed);
    const double rounding = std::clamp(w[ix(g.pucker)] + w[ix(g.funnel)], 0.0, 1.0);
    add_habits(w, style, g, rounding);
    add_brow_raises(w, g, face.brows, t);
    // Left/right asymmetry on the lower and mid face and brows.
    for (int k : g.left) w[ix(k)] *= 1 + style.asymmetry;
    for (int k : g.right) w[ix(k)] *= 1 - style.asymmetry;
    // Smooth noise: articulation noise and idle motion on an offset.
    for (size_t k = 0; k < 52; ++k) {
      const double sd = g.noise_sd[k] * style.noise + 0.6 * g.idle_sd[k] * style.idle_motion;
      if (sd > 0) w[k] += face.idle_offset[k] + sd * smooth_noise(face.knots[k], t, face.spacing);
    }
    // Rounded lips do not spread: smile / stretch (habit, idle motion) give way to rounding.
    for (int k : g.spread) w[ix(k)] *= 1 - 0.8 * rounding;
    for (size_t k = 0; k < 52; ++k) w[k] = std::clamp(w[k], 0.0, 1.0);
    seal_lips(w, g, style, closed, rounding);
    add_blinks(w, g, face.blinks, t);
    add_gaze(w, g, face, t);
    limit_weights(w, g);
    for (size_t k = 0; k < 52; ++k) o[f * kArkitCount + static_cast<int64_t>(k)] = static_cast<float>(w[k]);
  }
  return out;
}

torch::Tensor inner_lip_gap(const torch::Tensor& weights) {
  if (weights.dim() != 2 || weights.size(1) != kArkitCount) {
    throw DataError("inner_lip_gap: expected weights [T, 52]");
  }
  const auto& c = articulation_detail::lip_gap_coefficients();
  torch::Tensor coef = torch::empty({kArkitCount}, torch::kFloat64);
  for (int64_t k = 0; k < kArkitCount; ++k) coef[k] = c[static_cast<size_t>(k)];
  return articulation_detail::kLipGapRest + torch::mv(weights.to(torch::kFloat64), coef);
}

torch::Tensor eye_rotations(const torch::Tensor& weights) {
  using articulation_detail::shape_index;
  if (weights.dim() != 2 || weights.size(1) != kArkitCount) {
    throw DataError("eye_rotations: expected weights [T, 52]");
  }
  const torch::Tensor w = weights.to(torch::kFloat32).contiguous();
  auto col = [&](const char* n) { return w.select(1, shape_index(n)); };
  torch::Tensor rot = torch::zeros({w.size(0), 9}, torch::kFloat32);
  rot.select(1, 3).copy_(kEyeYawPerWeight * (col("eyeLookOutLeft") - col("eyeLookInLeft")));
  rot.select(1, 4).copy_(kEyePitchPerWeight * (col("eyeLookUpLeft") - col("eyeLookDownLeft")));
  rot.select(1, 6).copy_(kEyeYawPerWeight * (col("eyeLookInRight") - col("eyeLookOutRight")));
  rot.select(1, 7).copy_(kEyePitchPerWeight * (col("eyeLookUpRight") - col("eyeLookDownRight")));
  return rot;
}

}  // namespace phonemenet::synth
