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

struct Segment {
  double centre = 0;    // visual centre, seconds
  double acoustic = 0;  // acoustic centre
  double alpha = 1, theta_a = 15, theta_c = 15;
  double gain = 1;  // stress factor
  const VisemeTarget* target = nullptr;
  const std::array<float, 52>* factors = nullptr;  // subject's per-shape factors for this row
};

struct ShapeGroups {
  int jaw_open, mouth_close, pucker, funnel;
  std::vector<int> jaw, closure, rounding, spread, left, right, noisy;
  int smile_l, smile_r, cheek_squint_l, cheek_squint_r, eye_squint_l, eye_squint_r;
  int frown_l, frown_r, shrug_lower, brow_down_l, brow_down_r, brow_inner, brow_outer_l, brow_outer_r;
  int blink_l, blink_r, press_l, press_r;
  int eye_wide_l, eye_wide_r, mouth_left, mouth_right, jaw_left, jaw_right;
  int look_in_l, look_out_l, look_up_l, look_down_l, look_in_r, look_out_r, look_up_r, look_down_r;
};

const ShapeGroups& shape_groups() {
  static const ShapeGroups g = [] {
    ShapeGroups s{};
    auto idx = [](const char* n) {
      int i = arkit_index(n);
      if (i < 0) throw std::logic_error(std::string("unknown ARKit name ") + n);
      return i;
    };
    s.jaw_open = idx("jawOpen");
    s.mouth_close = idx("mouthClose");
    s.pucker = idx("mouthPucker");
    s.funnel = idx("mouthFunnel");
    s.jaw = {idx("jawOpen"), idx("mouthLowerDownLeft"), idx("mouthLowerDownRight")};
    s.closure = {idx("mouthClose"), idx("mouthPressLeft"), idx("mouthPressRight")};
    s.rounding = {idx("mouthPucker"), idx("mouthFunnel")};
    s.spread = {idx("mouthStretchLeft"), idx("mouthStretchRight"), idx("mouthSmileLeft"),
                idx("mouthSmileRight")};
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
      if (face) s.noisy.push_back(i);
    }
    return s;
  }();
  return g;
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
      double value = parse_number(fields[i].substr(eq + 1), name, line_no, "value of " + shape);
      if (value < 0 || value > 1) {
        throw FormatError(name, line_no, "value of " + shape + " must be in [0, 1], got " + quote(fields[i]));
      }
      for (int k : idx) {
        v.targets.back().weights[static_cast<size_t>(k)] = static_cast<float>(value);
        v.targets.back().specified[static_cast<size_t>(k)] = true;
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
  s.rounding_gain = round4(rng.uniform(0.75, 1.3));
  s.spread_gain = round4(rng.uniform(0.75, 1.3));
  double kind = rng.uniform();
  double amount = rng.uniform();
  if (kind < 0.4) {
    s.smile = round4(0.08 + 0.22 * amount);  // smiler
  } else if (kind < 0.7) {
    s.smile = round4(-0.06 - 0.19 * amount);  // frowner
  } else {
    s.smile = round4(-0.04 + 0.1 * amount);  // neutral
  }
  s.asymmetry = round4(rng.uniform(-0.25, 0.25));
  s.brow_activity = round4(rng.uniform(0.0, 0.45));
  s.blink_rate = round4(rng.uniform(8, 26));
  s.tension = round4(rng.uniform(0.0, 1.0));
  s.anticipation = round4(rng.uniform(0.015, 0.065));
  s.noise = round4(rng.uniform(0.003, 0.012));
  s.vowel_length = round4(rng.uniform(0.8, 1.25));
  s.consonant_length = round4(rng.uniform(0.85, 1.15));
  s.lips_parted = round4(rng.uniform(0.0, 0.08));
  s.brow_rest = round4(rng.uniform(-0.15, 0.2));
  s.eye_rest = round4(rng.uniform(-0.2, 0.2));
  s.mouth_shift = round4(rng.uniform(-0.12, 0.12));
  s.idiosyncrasy = round4(rng.uniform(0.1, 0.3));
  s.lead_silence = round4(rng.uniform(0.15, 0.35));
  s.gaze_range = round4(rng.uniform(0.04, 0.2));
  s.viseme_seed = rng.next() >> 12;  // 52 bits: exact in YAML readers that use doubles
  return s;
}

// ---------------------------------------------------------------------------------------------
// The model

torch::Tensor articulate(const std::vector<TimedPhone>& phones, int64_t num_frames, const SubjectStyle& style,
                         uint64_t noise_seed, const VisemeTable& table, const ArticulationOptions& options) {
  using namespace articulation_detail;  // NOLINT: function scope only
  if (num_frames < 1)
    throw DataError("articulate: num_frames must be >= 1, got " + std::to_string(num_frames));
  if (!(options.fps > 0)) throw DataError("articulate: fps must be > 0");
  const ShapeGroups& g = shape_groups();
  const double fps = options.fps;

  // Per-shape target gains of this subject.
  std::array<double, 52> gain{};
  gain.fill(style.articulation_gain);
  for (int k : g.jaw)
    gain[static_cast<size_t>(k)] = style.articulation_gain * style.jaw_gain * (1 - 0.25 * style.tension);
  for (int k : g.rounding) gain[static_cast<size_t>(k)] = style.articulation_gain * style.rounding_gain;
  for (int k : g.spread) gain[static_cast<size_t>(k)] = style.articulation_gain * style.spread_gain;
  for (int k : g.closure) gain[static_cast<size_t>(k)] = 1 + 0.25 * style.tension;
  const double theta_scale = 1 + 0.5 * style.tension;

  // This subject's fixed factors on each (table row, shape) target.
  std::vector<std::array<float, 52>> idio(table.rows().size());
  for (size_t r = 0; r < idio.size(); ++r) {
    SynthRng row_rng(derive_seed(style.viseme_seed, {static_cast<uint64_t>(r)}));
    for (size_t k = 0; k < 52; ++k) {
      double f = std::exp(style.idiosyncrasy * row_rng.normal());
      idio[r][k] = static_cast<float>(std::clamp(f, 0.5, 2.0));
    }
    for (int k : g.closure) idio[r][static_cast<size_t>(k)] = 1.0f;
  }

  // Segments (diphthongs split in two halves).
  std::vector<Segment> segs;
  double prev_start = -1e300;
  for (const TimedPhone& p : phones) {
    if (!(p.end >= p.start) || p.start < prev_start || !std::isfinite(p.start) || !std::isfinite(p.end)) {
      throw DataError("articulate: phone " + quote(p.phone) + " has a bad time span [" +
                      std::to_string(p.start) + ", " + std::to_string(p.end) + "]");
    }
    prev_start = p.start;
    const Viseme& v = table.find(p.phone);
    const size_t row = static_cast<size_t>(&v - table.rows().data());
    int stress = stress_digit(p.phone);
    double stress_gain = stress == 1 ? 1.1 : stress == 0 ? 0.85 : 1.0;
    size_t n = v.targets.size();
    double part = (p.end - p.start) / static_cast<double>(n);
    for (size_t i = 0; i < n; ++i) {
      Segment s;
      s.acoustic = p.start + part * (static_cast<double>(i) + 0.5);
      s.centre = s.acoustic - std::min(style.anticipation, 0.3 * (p.end - p.start));
      s.alpha = v.dominance;
      s.theta_a = v.anticipation_rate * theta_scale;
      s.theta_c = v.carryover_rate * theta_scale;
      s.gain = stress_gain;
      s.target = &v.targets[i];
      s.factors = &idio[row];
      segs.push_back(s);
    }
  }

  SynthRng rng(noise_seed);
  const double duration = static_cast<double>(num_frames) / fps;

  // Brow pulses on stressed vowels.
  struct Pulse {
    double centre, amp;
  };
  std::vector<Pulse> pulses;
  for (const TimedPhone& p : phones) {
    if (stress_digit(p.phone) != 1) continue;
    double take = rng.uniform();
    double amp = style.brow_activity * rng.uniform(0.7, 1.0);
    if (take < 0.8) pulses.push_back({0.5 * (p.start + p.end), amp});
  }
  // Blinks: Poisson arrivals, at least 0.8 s apart.
  struct Blink {
    double start, amp, right_delay;
  };
  std::vector<Blink> blinks;
  if (style.blink_rate > 0) {
    double rate = style.blink_rate / 60.0;
    double t = -std::log(1 - rng.uniform()) / rate * 0.5;
    while (t < duration) {
      blinks.push_back({t, rng.uniform(0.85, 1.0), rng.uniform(0.0, 0.012)});
      t += std::max(0.8, -std::log(1 - rng.uniform()) / rate);
    }
  }
  // Gaze fixations (x > 0: toward the subject's left, y > 0: up).
  struct Fixation {
    double start, x, y;
  };
  std::vector<Fixation> fixations;
  for (double ft = 0; ft < duration;) {
    double x = style.gaze_range * rng.uniform(-1.0, 1.0);
    double y = style.gaze_range * rng.uniform(-1.0, 1.0);
    fixations.push_back({ft, x, y});
    ft += rng.uniform(0.4, 2.0);
  }
  // Smooth noise knots per noisy shape.
  const double spacing = options.noise_knot_spacing;
  size_t n_knots = static_cast<size_t>(std::ceil(duration / spacing)) + 4;
  std::vector<std::vector<double>> knots(g.noisy.size(), std::vector<double>(n_knots));
  for (auto& row : knots) {
    for (double& x : row) x = rng.normal();
  }

  torch::Tensor out = torch::zeros({num_frames, kArkitCount}, torch::kFloat32);
  float* o = out.data_ptr<float>();
  const double u = options.unspecified_dominance;
  std::array<double, 52> num{}, den{}, w{};
  for (int64_t f = 0; f < num_frames; ++f) {
    const double t = static_cast<double>(f) / fps;
    num.fill(0);
    den.fill(0);
    for (const Segment& s : segs) {
      double tau = t - s.centre;
      double d = s.alpha * std::exp(-(tau < 0 ? s.theta_a * -tau : s.theta_c * tau));
      if (d < 1e-9) continue;
      const VisemeTarget& tg = *s.target;
      for (size_t k = 0; k < 52; ++k) {
        if (tg.specified[k]) {
          num[k] += d * tg.weights[k] * gain[k] * s.gain * (*s.factors)[k];
          den[k] += d;
        } else {
          den[k] += d * u;
        }
      }
    }
    for (size_t k = 0; k < 52; ++k) w[k] = num[k] / (den[k] + 1e-6);

    // Habitual smile / frown (faded while the lips are rounded), tension.
    double rounding =
        std::clamp(w[static_cast<size_t>(g.pucker)] + w[static_cast<size_t>(g.funnel)], 0.0, 1.0);
    if (style.smile > 0) {
      double s = style.smile * (1 - rounding);
      w[static_cast<size_t>(g.smile_l)] += s;
      w[static_cast<size_t>(g.smile_r)] += s;
      w[static_cast<size_t>(g.cheek_squint_l)] += 0.5 * s;
      w[static_cast<size_t>(g.cheek_squint_r)] += 0.5 * s;
      w[static_cast<size_t>(g.eye_squint_l)] += 0.15 * style.smile;
      w[static_cast<size_t>(g.eye_squint_r)] += 0.15 * style.smile;
    } else if (style.smile < 0) {
      double fr = -style.smile;
      w[static_cast<size_t>(g.frown_l)] += fr * (1 - 0.5 * rounding);
      w[static_cast<size_t>(g.frown_r)] += fr * (1 - 0.5 * rounding);
      w[static_cast<size_t>(g.shrug_lower)] += 0.4 * fr;
      w[static_cast<size_t>(g.brow_down_l)] += 0.3 * fr;
      w[static_cast<size_t>(g.brow_down_r)] += 0.3 * fr;
    }
    w[static_cast<size_t>(g.press_l)] += 0.08 * style.tension;
    w[static_cast<size_t>(g.press_r)] += 0.08 * style.tension;

    // Resting pose; the lip parting gives way to bilabial closure.
    double open = 1 - std::clamp(w[static_cast<size_t>(g.mouth_close)] / 0.3, 0.0, 1.0);
    w[static_cast<size_t>(g.jaw_open)] += style.lips_parted * open;
    for (int k : {g.jaw[1], g.jaw[2]}) w[static_cast<size_t>(k)] += 0.6 * style.lips_parted * open;
    if (style.brow_rest > 0) {
      w[static_cast<size_t>(g.brow_inner)] += style.brow_rest;
      w[static_cast<size_t>(g.brow_outer_l)] += 0.5 * style.brow_rest;
      w[static_cast<size_t>(g.brow_outer_r)] += 0.5 * style.brow_rest;
    } else {
      w[static_cast<size_t>(g.brow_down_l)] -= style.brow_rest;
      w[static_cast<size_t>(g.brow_down_r)] -= style.brow_rest;
    }
    if (style.eye_rest > 0) {
      w[static_cast<size_t>(g.eye_wide_l)] += style.eye_rest;
      w[static_cast<size_t>(g.eye_wide_r)] += style.eye_rest;
    } else {
      w[static_cast<size_t>(g.eye_squint_l)] -= style.eye_rest;
      w[static_cast<size_t>(g.eye_squint_r)] -= style.eye_rest;
    }
    if (style.mouth_shift > 0) {
      w[static_cast<size_t>(g.mouth_left)] += style.mouth_shift;
      w[static_cast<size_t>(g.jaw_left)] += 0.3 * style.mouth_shift;
    } else {
      w[static_cast<size_t>(g.mouth_right)] -= style.mouth_shift;
      w[static_cast<size_t>(g.jaw_right)] -= 0.3 * style.mouth_shift;
    }

    // Brows: the strongest pulse covering t (raised cosine, half-width 0.18 s).
    double brow = 0;
    for (const Pulse& p : pulses) {
      double x = (t - p.centre) / 0.18;
      if (std::abs(x) < 1) brow = std::max(brow, p.amp * 0.5 * (1 + std::cos(kPi * x)));
    }
    w[static_cast<size_t>(g.brow_inner)] += brow;
    w[static_cast<size_t>(g.brow_outer_l)] += 0.7 * brow;
    w[static_cast<size_t>(g.brow_outer_r)] += 0.7 * brow;

    // Left/right asymmetry on the lower and mid face and brows.
    for (int k : g.left) w[static_cast<size_t>(k)] *= 1 + style.asymmetry;
    for (int k : g.right) w[static_cast<size_t>(k)] *= 1 - style.asymmetry;

    // Smooth noise.
    for (size_t j = 0; j < g.noisy.size(); ++j) {
      w[static_cast<size_t>(g.noisy[j])] += style.noise * smooth_noise(knots[j], t, spacing);
    }

    // Blinks (symmetric apart from a few ms of delay).
    double bl = 0, br = 0;
    for (const Blink& b : blinks) {
      bl = std::max(bl, b.amp * blink_profile(t - b.start));
      br = std::max(br, b.amp * blink_profile(t - b.start - b.right_delay));
    }
    w[static_cast<size_t>(g.blink_l)] += bl;
    w[static_cast<size_t>(g.blink_r)] += br;
    w[static_cast<size_t>(g.eye_squint_l)] += 0.12 * bl;
    w[static_cast<size_t>(g.eye_squint_r)] += 0.12 * br;

    // Gaze: hold the current fixation, 40 ms saccade from the previous one.
    size_t fi = 0;
    while (fi + 1 < fixations.size() && fixations[fi + 1].start <= t) ++fi;
    double gx = fixations[fi].x, gy = fixations[fi].y;
    if (fi > 0) {
      double a = smoothstep((t - fixations[fi].start) / 0.04);
      gx = fixations[fi - 1].x + a * (gx - fixations[fi - 1].x);
      gy = fixations[fi - 1].y + a * (gy - fixations[fi - 1].y);
    }
    if (gx > 0) {
      w[static_cast<size_t>(g.look_out_l)] += gx;
      w[static_cast<size_t>(g.look_in_r)] += gx;
    } else {
      w[static_cast<size_t>(g.look_in_l)] -= gx;
      w[static_cast<size_t>(g.look_out_r)] -= gx;
    }
    for (int k : {gy > 0 ? g.look_up_l : g.look_down_l, gy > 0 ? g.look_up_r : g.look_down_r}) {
      w[static_cast<size_t>(k)] += std::abs(gy);
    }

    for (size_t k = 0; k < 52; ++k)
      o[f * kArkitCount + static_cast<int64_t>(k)] = static_cast<float>(std::clamp(w[k], 0.0, 1.0));
  }
  return out;
}

}  // namespace phonemenet::synth
