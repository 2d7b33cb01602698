// Live Link Face CSV (reader + writer) and BEAT JSON (reader).
#include "phonemenet/formats/llf_csv.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <utility>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/beat_json.h"

namespace phonemenet {
namespace llf_csv_detail {

/// Weights may leave [0, 1] by this much (float noise) and are clamped; more is an error.
constexpr double kWeightTolerance = 1e-3;

/// Parses the whole cell as a float (no spaces inside, no leading '+'); false when it is not a number.
bool parse_float_cell(const std::string& cell, float& out) {
  if (cell.empty()) return false;
  const char* b = cell.data();
  const char* e = b + cell.size();
  auto r = std::from_chars(b, e, out);
  return r.ec == std::errc() && r.ptr == e;
}

bool parse_int_cell(const std::string& cell, long long& out) {
  if (cell.empty()) return false;
  const char* b = cell.data();
  const char* e = b + cell.size();
  auto r = std::from_chars(b, e, out);
  return r.ec == std::errc() && r.ptr == e;
}

/// Splits a line at commas (LLF cells are never quoted).
std::vector<std::string> split_cells(const std::string& line) {
  std::vector<std::string> cells;
  size_t start = 0;
  while (true) {
    size_t comma = line.find(',', start);
    if (comma == std::string::npos) {
      cells.push_back(trim(line.substr(start)));
      break;
    }
    cells.push_back(trim(line.substr(start, comma - start)));
    start = comma + 1;
  }
  return cells;
}

/// Parses `HH:MM:SS:FF.fff` into a position in timecode frames (seconds * timecode_fps);
/// false with `why` when malformed.
bool parse_timecode(const std::string& s, double timecode_fps, double& frames, std::string& why) {
  // Exactly four ':'-separated fields; the last may carry a fraction.
  std::array<std::string, 4> f;
  size_t pos = 0;
  for (int k = 0; k < 4; ++k) {
    size_t c = k < 3 ? s.find(':', pos) : s.size();
    if (c == std::string::npos) {
      why = "expected HH:MM:SS:FF.fff";
      return false;
    }
    f[static_cast<size_t>(k)] = s.substr(pos, c - pos);
    pos = c + 1;
  }
  if (f[3].find(':') != std::string::npos) {
    why = "expected HH:MM:SS:FF.fff";
    return false;
  }
  auto all_digits = [](const std::string& x) {
    return !x.empty() && std::all_of(x.begin(), x.end(), [](char c) { return c >= '0' && c <= '9'; });
  };
  std::string ff = f[3], frac;
  size_t dot = ff.find('.');
  if (dot != std::string::npos) {
    frac = ff.substr(dot + 1);
    ff = ff.substr(0, dot);
    if (!all_digits(frac)) {
      why = "bad sub-frame fraction";
      return false;
    }
  }
  if (!all_digits(f[0]) || !all_digits(f[1]) || !all_digits(f[2]) || !all_digits(ff) || f[0].size() > 3 ||
      f[1].size() > 2 || f[2].size() > 2 || ff.size() > 3 || frac.size() > 9) {
    why = "expected HH:MM:SS:FF.fff";
    return false;
  }
  const int hh = std::stoi(f[0]), mm = std::stoi(f[1]), ss = std::stoi(f[2]), fr = std::stoi(ff);
  if (mm >= 60 || ss >= 60) {
    why = "minutes/seconds must be below 60";
    return false;
  }
  if (fr >= static_cast<int>(std::ceil(timecode_fps))) {
    why = "frame " + std::to_string(fr) + " is not below the timecode rate " +
          quote(std::to_string(timecode_fps));
    return false;
  }
  double fraction = 0.0;
  if (!frac.empty()) {
    const std::string digits = "0." + frac;
    std::from_chars(digits.data(), digits.data() + digits.size(), fraction);  // locale-independent
  }
  frames = (hh * 3600.0 + mm * 60.0 + ss) * timecode_fps + fr + fraction;
  return true;
}

enum class ColumnKind { kTimecode, kCount, kShape, kRotation };

struct Column {
  ColumnKind kind;
  int index = -1;  // canonical shape index or rotation index
  std::string name;
};

std::string format_float(float v) {
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, r.ptr);
}

/// A value checked as an ARKit weight: finite, within [0, 1] up to the tolerance, clamped.
float checked_weight(float v, bool& ok) {
  ok = std::isfinite(v) && v >= -kWeightTolerance && v <= 1.0 + kWeightTolerance;
  return std::min(1.0f, std::max(0.0f, v));
}

/// Sample rate from the median row delta (in timecode frames): a whole number of timecode frames per
/// row (or rows per frame) gives an exact ratio of the timecode rate (30 on 60, 29.97 on 29.97, 59.94
/// on 29.97); otherwise the raw rate, rounded when within 0.5% of an integer (25 on 60: 2.4 frames).
double snap_fps(double timecode_fps, double median_frames) {
  auto near_int = [](double x, double& k) {
    k = std::round(x);
    return k >= 1 && std::abs(x - k) <= 0.01 * k;
  };
  double k = 0;
  if (near_int(median_frames, k)) return timecode_fps / k;
  if (near_int(1.0 / median_frames, k)) return timecode_fps * k;
  const double raw = timecode_fps / median_frames;
  const double r = std::round(raw);
  return r >= 1 && std::abs(raw - r) <= 0.005 * r ? r : raw;
}

}  // namespace llf_csv_detail

LlfTake parse_llf_csv(const std::string& bytes, const std::string& name, const LlfReadOptions& options) {
  namespace d = llf_csv_detail;
  if (!(options.timecode_fps > 0) || !std::isfinite(options.timecode_fps))
    throw FormatError(name, 0,
                      "timecode fps must be positive, got " + quote(std::to_string(options.timecode_fps)));
  if (bytes.empty()) throw FormatError(name, 1, "empty file, expected a Live Link Face CSV header");

  // Split lines ("\n" or "\r\n"), remembering whether the last one ended with a newline.
  std::vector<std::string> lines;
  size_t pos = 0;
  bool last_terminated = true;
  while (pos < bytes.size()) {
    size_t nl = bytes.find('\n', pos);
    std::string line;
    if (nl == std::string::npos) {
      line = bytes.substr(pos);
      pos = bytes.size();
      last_terminated = false;
    } else {
      line = bytes.substr(pos, nl - pos);
      pos = nl + 1;
    }
    if (!line.empty() && line.back() == '\r') line.pop_back();
    lines.push_back(std::move(line));
  }
  // Blank lines are allowed only at the end.
  size_t n_lines = lines.size();
  while (n_lines > 0 && trim(lines[n_lines - 1]).empty()) --n_lines;
  if (n_lines > 0 && n_lines < lines.size()) last_terminated = true;
  for (size_t i = 0; i < n_lines; ++i)
    if (trim(lines[i]).empty()) throw FormatError(name, static_cast<int64_t>(i + 1), "blank line");
  if (n_lines == 0) throw FormatError(name, 1, "empty file, expected a Live Link Face CSV header");

  // Header.
  std::string header = lines[0];
  if (header.size() >= 3 && header.compare(0, 3, "\xEF\xBB\xBF") == 0) header = header.substr(3);
  const std::vector<std::string> names = d::split_cells(header);
  std::vector<d::Column> cols;
  std::vector<int> shape_col(kArkitCount, -1), rot_col(9, -1);
  int timecode_col = -1, count_col = -1;
  std::vector<std::string> unknown;
  for (size_t c = 0; c < names.size(); ++c) {
    const std::string& n = names[c];
    const std::string low = to_lower(n);
    d::Column col{d::ColumnKind::kShape, -1, n};
    int* slot = nullptr;
    if (low == "timecode") {
      col.kind = d::ColumnKind::kTimecode;
      slot = &timecode_col;
    } else if (low == "blendshapecount") {
      col.kind = d::ColumnKind::kCount;
      slot = &count_col;
    } else {
      const auto& rots = llf_rotation_names();
      for (size_t r = 0; r < rots.size(); ++r)
        if (to_lower(rots[r]) == low) {
          col.kind = d::ColumnKind::kRotation;
          col.index = static_cast<int>(r);
          slot = &rot_col[r];
        }
      if (!slot) {
        col.index = arkit_index(n);
        if (col.index < 0) {
          unknown.push_back(quote(n));
          cols.push_back(col);
          continue;
        }
        slot = &shape_col[static_cast<size_t>(col.index)];
      }
    }
    if (*slot >= 0)
      throw FormatError(name, 1,
                        "duplicate column " + quote(n) + " (same as column " +
                            quote(names[static_cast<size_t>(*slot)]) + ")");
    *slot = static_cast<int>(c);
    cols.push_back(col);
  }
  if (!unknown.empty()) {
    std::string list;
    for (const auto& u : unknown) list += (list.empty() ? "" : ", ") + u;
    throw FormatError(name, 1,
                      "unknown column(s) " + list +
                          "; expected Timecode, BlendShapeCount, ARKit shapes and " + "head/eye rotations");
  }
  if (timecode_col < 0) throw FormatError(name, 1, "no 'Timecode' column in header " + quote(header));
  int n_shapes = 0, n_rot = 0;
  for (int c : shape_col) n_shapes += c >= 0;
  for (int c : rot_col) n_rot += c >= 0;
  if (n_shapes == 0) throw FormatError(name, 1, "no ARKit blendshape columns in header");
  if (n_rot != 0 && n_rot != 9) {
    std::string missing;
    for (size_t r = 0; r < 9; ++r)
      if (rot_col[r] < 0) missing += (missing.empty() ? "" : ", ") + quote(llf_rotation_names()[r]);
    throw FormatError(name, 1, "rotation columns incomplete: missing " + missing);
  }
  if (n_lines < 2) throw FormatError(name, 1, "header only, no data rows");

  const int64_t T = static_cast<int64_t>(n_lines) - 1;
  torch::Tensor weights = torch::zeros({T, kArkitCount}, torch::kFloat32);
  torch::Tensor rotations = n_rot ? torch::zeros({T, 9}, torch::kFloat32) : torch::Tensor();
  float* w = weights.data_ptr<float>();
  float* rp = n_rot ? rotations.data_ptr<float>() : nullptr;
  std::vector<double> frames(static_cast<size_t>(T));

  for (int64_t t = 0; t < T; ++t) {
    const int64_t line_no = t + 2;
    const std::string& line = lines[static_cast<size_t>(t + 1)];
    const std::vector<std::string> cells = d::split_cells(line);
    if (cells.size() != cols.size()) {
      const bool truncated = t == T - 1 && !last_terminated && cells.size() < cols.size();
      throw FormatError(name, line_no,
                        std::string(truncated ? "truncated last line: " : "wrong number of cells: ") +
                            std::to_string(cells.size()) + " cells, header has " +
                            std::to_string(cols.size()) + " (row " + quote(line) + ")");
    }
    for (size_t c = 0; c < cols.size(); ++c) {
      const d::Column& col = cols[c];
      const std::string& cell = cells[c];
      auto bad = [&](const std::string& what) {
        return FormatError(name, line_no, "column " + quote(col.name) + ": " + what + ", got " + quote(cell));
      };
      switch (col.kind) {
        case d::ColumnKind::kTimecode: {
          std::string why;
          if (!d::parse_timecode(cell, options.timecode_fps, frames[static_cast<size_t>(t)], why))
            throw bad("malformed timecode (" + why + ")");
          break;
        }
        case d::ColumnKind::kCount: {
          long long v = 0;
          if (!d::parse_int_cell(cell, v)) throw bad("expected an integer");
          if (v != n_shapes + n_rot)
            throw bad("BlendShapeCount should equal the " + std::to_string(n_shapes) + " shape + " +
                      std::to_string(n_rot) + " rotation columns present (" +
                      std::to_string(n_shapes + n_rot) + ")");
          break;
        }
        case d::ColumnKind::kShape: {
          float v = 0;
          if (!d::parse_float_cell(cell, v)) throw bad("expected a number");
          bool ok = false;
          float clamped = d::checked_weight(v, ok);
          if (!std::isfinite(v)) throw bad("expected a finite number");
          if (!ok) throw bad("ARKit weight outside [0, 1]");
          w[t * kArkitCount + col.index] = clamped;
          break;
        }
        case d::ColumnKind::kRotation: {
          float v = 0;
          if (!d::parse_float_cell(cell, v)) throw bad("expected a number");
          if (!std::isfinite(v)) throw bad("expected a finite number");
          rp[t * 9 + col.index] = v;
          break;
        }
      }
    }
  }

  // Timecode deltas: strictly increasing, consistent with the median delta.
  double fps = options.timecode_fps;
  if (T >= 2) {
    std::vector<double> deltas(static_cast<size_t>(T - 1));
    for (int64_t t = 1; t < T; ++t) {
      const double dlt = frames[static_cast<size_t>(t)] - frames[static_cast<size_t>(t - 1)];
      if (!(dlt > 0)) {
        const std::string tc =
            d::split_cells(lines[static_cast<size_t>(t + 1)])[static_cast<size_t>(timecode_col)];
        const std::string prev =
            d::split_cells(lines[static_cast<size_t>(t)])[static_cast<size_t>(timecode_col)];
        throw FormatError(name, t + 2,
                          "column 'Timecode': timecode " + quote(tc) +
                              (dlt < 0 ? " goes backwards" : " repeats") + " (previous row " + quote(prev) +
                              ")");
      }
      deltas[static_cast<size_t>(t - 1)] = dlt;
    }
    std::vector<double> sorted = deltas;
    std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>((sorted.size() - 1) / 2),
                     sorted.end());
    const double median = sorted[(sorted.size() - 1) / 2];
    for (int64_t t = 1; t < T; ++t) {
      const double dlt = deltas[static_cast<size_t>(t - 1)];
      if (std::abs(dlt - median) > 0.5 * median) {
        const std::string tc =
            d::split_cells(lines[static_cast<size_t>(t + 1)])[static_cast<size_t>(timecode_col)];
        const std::string prev =
            d::split_cells(lines[static_cast<size_t>(t)])[static_cast<size_t>(timecode_col)];
        char buf[160];
        std::snprintf(buf, sizeof(buf), "%.3f timecode frames after %s, but the take advances %.3f per row",
                      dlt, quote(prev).c_str(), median);
        throw FormatError(name, t + 2,
                          "column 'Timecode': inconsistent timecode delta at " + quote(tc) + ": " + buf +
                              " (dropped or duplicated frames)");
      }
    }
    fps = d::snap_fps(options.timecode_fps, median);
  }

  LlfTake take;
  take.present.assign(kArkitCount, false);
  for (int i = 0; i < kArkitCount; ++i)
    take.present[static_cast<size_t>(i)] = shape_col[static_cast<size_t>(i)] >= 0;
  if (options.swap_jaw_mouth_lr) {
    const int jl = arkit_index("jawLeft"), jr = arkit_index("jawRight");
    const int ml = arkit_index("mouthLeft"), mr = arkit_index("mouthRight");
    weights = weights.index_select(1, [&] {
      std::vector<int64_t> perm(kArkitCount);
      for (int i = 0; i < kArkitCount; ++i) perm[static_cast<size_t>(i)] = i;
      std::swap(perm[static_cast<size_t>(jl)], perm[static_cast<size_t>(jr)]);
      std::swap(perm[static_cast<size_t>(ml)], perm[static_cast<size_t>(mr)]);
      return torch::tensor(perm, torch::kInt64);
    }());
    bool tmp = take.present[static_cast<size_t>(jl)];
    take.present[static_cast<size_t>(jl)] = take.present[static_cast<size_t>(jr)];
    take.present[static_cast<size_t>(jr)] = tmp;
    tmp = take.present[static_cast<size_t>(ml)];
    take.present[static_cast<size_t>(ml)] = take.present[static_cast<size_t>(mr)];
    take.present[static_cast<size_t>(mr)] = tmp;
  }
  take.weights = weights.contiguous();
  take.rotations = rotations;
  take.times.resize(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t)
    take.times[static_cast<size_t>(t)] = frames[static_cast<size_t>(t)] / options.timecode_fps;
  take.fps = fps;
  take.timecode_fps = options.timecode_fps;
  return take;
}

LlfTake read_llf_csv(const std::string& path, const LlfReadOptions& options) {
  return parse_llf_csv(read_file_bytes(path), path, options);
}

std::string format_llf_timecode(double seconds, double timecode_fps) {
  TORCH_CHECK(std::isfinite(seconds) && seconds >= 0, "format_llf_timecode: seconds must be >= 0, got ",
              seconds);
  TORCH_CHECK(std::isfinite(timecode_fps) && timecode_fps > 0, "format_llf_timecode: bad timecode fps ",
              timecode_fps);
  // Work in integer thousandths of a timecode frame so that the fields carry consistently.
  const int frames_per_second = static_cast<int>(std::ceil(timecode_fps));
  double whole = std::floor(seconds + 1e-9);
  double within = std::max(0.0, seconds - whole);
  long long milli = std::llround(within * timecode_fps * 1000.0);
  if (milli >= static_cast<long long>(frames_per_second) * 1000) {
    whole += 1;
    milli = 0;
  }
  const long long total = static_cast<long long>(whole);
  const long long hh = total / 3600, mm = (total / 60) % 60, ss = total % 60;
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%02lld:%02lld:%02lld:%02lld.%03lld", hh, mm, ss, milli / 1000,
                milli % 1000);
  return buf;
}

std::string encode_llf_csv(const torch::Tensor& weights, double fps, const torch::Tensor& rotations,
                           double timecode_fps, double start_seconds) {
  namespace d = llf_csv_detail;
  TORCH_CHECK(weights.defined() && weights.dim() == 2 && weights.size(1) == kArkitCount,
              "encode_llf_csv: weights must be [T, 52], got ",
              weights.defined() ? weights.sizes() : c10::IntArrayRef{});
  TORCH_CHECK(std::isfinite(fps) && fps > 0, "encode_llf_csv: fps must be positive, got ", fps);
  TORCH_CHECK(std::isfinite(timecode_fps) && timecode_fps > 0, "encode_llf_csv: bad timecode fps ",
              timecode_fps);
  TORCH_CHECK(std::isfinite(start_seconds) && start_seconds >= 0, "encode_llf_csv: bad start ",
              start_seconds);
  const int64_t T = weights.size(0);
  TORCH_CHECK(T >= 1, "encode_llf_csv: need at least one frame");
  torch::Tensor w = weights.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  torch::Tensor r;
  if (rotations.defined()) {
    TORCH_CHECK(rotations.dim() == 2 && rotations.size(0) == T && rotations.size(1) == 9,
                "encode_llf_csv: rotations must be [T, 9] with T = ", T, ", got ", rotations.sizes());
    r = rotations.detach().to(torch::kCPU, torch::kFloat32).contiguous();
    TORCH_CHECK(torch::isfinite(r).all().item<bool>(), "encode_llf_csv: rotations must be finite");
  }
  TORCH_CHECK(torch::isfinite(w).all().item<bool>(), "encode_llf_csv: weights must be finite");
  TORCH_CHECK(
      w.min().item<float>() >= -d::kWeightTolerance && w.max().item<float>() <= 1.0 + d::kWeightTolerance,
      "encode_llf_csv: weights must lie in [0, 1] (clamp first)");
  std::vector<int> llf_to_canon;
  for (const auto& n : arkit_llf_csv_order()) llf_to_canon.push_back(arkit_index(n));

  std::string out = "Timecode,BlendShapeCount";
  for (const auto& n : arkit_llf_csv_order()) out += "," + n;
  for (const auto& n : llf_rotation_names()) out += "," + n;
  out += "\n";
  const float* wp = w.data_ptr<float>();
  const float* rp = r.defined() ? r.data_ptr<float>() : nullptr;
  for (int64_t t = 0; t < T; ++t) {
    out += format_llf_timecode(start_seconds + static_cast<double>(t) / fps, timecode_fps);
    out += ",61";
    for (int c : llf_to_canon) {
      out += ",";
      out += d::format_float(std::min(1.0f, std::max(0.0f, wp[t * kArkitCount + c])));
    }
    for (int k = 0; k < 9; ++k) {
      out += ",";
      out += rp ? d::format_float(rp[t * 9 + k]) : std::string("0");
    }
    out += "\n";
  }
  return out;
}

void write_llf_csv(const std::string& path, const torch::Tensor& weights, double fps,
                   const torch::Tensor& rotations, double timecode_fps, double start_seconds) {
  write_file_bytes(path, encode_llf_csv(weights, fps, rotations, timecode_fps, start_seconds));
}

// ---------------------------------------------------------------------------------------------
// BEAT JSON

BeatTake parse_beat_json(const std::string& bytes, const std::string& name, double fps) {
  namespace d = llf_csv_detail;
  using nlohmann::json;
  if (!(fps > 0) || !std::isfinite(fps))
    throw FormatError(name, 0, "fps must be positive, got " + std::to_string(fps));
  json doc;
  try {
    doc = json::parse(bytes);
  } catch (const json::parse_error& e) {
    throw FormatError::at_offset(name, static_cast<int64_t>(e.byte),
                                 std::string("invalid JSON: ") + e.what());
  } catch (const json::exception& e) {  // e.g. number overflow
    throw FormatError(name, 0, std::string("invalid JSON: ") + e.what());
  }
  if (!doc.is_object())
    throw FormatError(name, 0, "expected a JSON object with \"frames\", got " + quote(doc.dump()));
  auto fr = doc.find("frames");
  if (fr == doc.end() || !fr->is_array()) throw FormatError(name, 0, "missing \"frames\" array");
  const json& frames = *fr;

  std::vector<int> order;  // canonical index per weight position; empty until known
  auto nm = doc.find("names");
  if (nm != doc.end()) {
    if (!nm->is_array())
      throw FormatError(name, 0, "\"names\" must be an array of strings, got " + quote(nm->dump()));
    std::vector<bool> seen(kArkitCount, false);
    for (size_t k = 0; k < nm->size(); ++k) {
      const json& n = (*nm)[k];
      if (!n.is_string())
        throw FormatError(name, 0,
                          "names[" + std::to_string(k) + "]: expected a string, got " + quote(n.dump()));
      const int idx = arkit_index(n.get<std::string>());
      if (idx < 0)
        throw FormatError(
            name, 0, "names[" + std::to_string(k) + "]: unknown ARKit name " + quote(n.get<std::string>()));
      if (seen[static_cast<size_t>(idx)])
        throw FormatError(
            name, 0, "names[" + std::to_string(k) + "]: duplicate ARKit name " + quote(n.get<std::string>()));
      seen[static_cast<size_t>(idx)] = true;
      order.push_back(idx);
    }
    if (order.empty()) throw FormatError(name, 0, "\"names\" is empty");
  }

  const int64_t T = static_cast<int64_t>(frames.size());
  if (T == 0) throw FormatError(name, 0, "\"frames\" is empty");
  torch::Tensor weights = torch::zeros({T, kArkitCount}, torch::kFloat32);
  float* w = weights.data_ptr<float>();
  std::vector<double> times(static_cast<size_t>(T));
  bool have_time = false;
  for (int64_t t = 0; t < T; ++t) {
    const std::string where = "frames[" + std::to_string(t) + "]";
    const json& f = frames[static_cast<size_t>(t)];
    if (!f.is_object()) throw FormatError(name, 0, where + ": expected an object, got " + quote(f.dump()));
    auto wt = f.find("weights");
    if (wt == f.end() || !wt->is_array()) throw FormatError(name, 0, where + ": missing \"weights\" array");
    const size_t n = wt->size();
    if (order.empty()) {
      const auto* names = n == 51 ? &arkit_beat_order() : n == 52 ? &arkit_alphabetical_order() : nullptr;
      if (!names) throw FormatError(name, 0, where + ": expected 51 or 52 weights, got " + std::to_string(n));
      for (const auto& s : *names) order.push_back(arkit_index(s));
    }
    if (n != order.size())
      throw FormatError(
          name, 0,
          where + ": expected " + std::to_string(order.size()) + " weights, got " + std::to_string(n));
    for (size_t k = 0; k < n; ++k) {
      const json& v = (*wt)[k];
      if (!v.is_number())
        throw FormatError(
            name, 0,
            where + ".weights[" + std::to_string(k) + "]: expected a number, got " + quote(v.dump()));
      const double x = v.get<double>();
      bool ok = false;
      const float c = d::checked_weight(static_cast<float>(x), ok);
      if (!std::isfinite(x))
        throw FormatError(
            name, 0,
            where + ".weights[" + std::to_string(k) + "]: expected a finite number, got " + quote(v.dump()));
      if (!ok)
        throw FormatError(name, 0,
                          where + ".weights[" + std::to_string(k) + "] (" +
                              arkit_names()[static_cast<size_t>(order[k])] +
                              "): ARKit weight outside [0, 1], got " + quote(v.dump()));
      w[t * kArkitCount + order[k]] = c;
    }
    auto tm = f.find("time");
    if (tm != f.end()) {
      if (!tm->is_number() || !std::isfinite(tm->get<double>()))
        throw FormatError(name, 0, where + ".time: expected a finite number, got " + quote(tm->dump()));
      if (t > 0 && !have_time) throw FormatError(name, 0, where + ": has \"time\" but earlier frames do not");
      have_time = true;
      times[static_cast<size_t>(t)] = tm->get<double>();
      if (t > 0 && !(times[static_cast<size_t>(t)] > times[static_cast<size_t>(t - 1)]))
        throw FormatError(name, 0,
                          where + ".time: " + quote(tm->dump()) + " does not increase (previous " +
                              quote(frames[static_cast<size_t>(t - 1)]["time"].dump()) + ")");
    } else {
      if (have_time) throw FormatError(name, 0, where + ": missing \"time\" (earlier frames have it)");
      times[static_cast<size_t>(t)] = static_cast<double>(t) / fps;
    }
  }
  BeatTake take;
  take.weights = weights;
  take.present.assign(kArkitCount, false);
  for (int i : order) take.present[static_cast<size_t>(i)] = true;
  take.times = std::move(times);
  take.fps = fps;
  return take;
}

BeatTake read_beat_json(const std::string& path, double fps) {
  return parse_beat_json(read_file_bytes(path), path, fps);
}

}  // namespace phonemenet
