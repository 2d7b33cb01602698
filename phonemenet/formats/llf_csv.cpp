// Live Link Face CSV: reader (header mapping, row parsing, time-axis repair) and writer.
#include "phonemenet/formats/llf_csv.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <utility>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"

namespace phonemenet {
namespace llf_csv_detail {

/// The writer accepts weights this close to [0, 1] (float noise) and clamps them.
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

/// Sample rate from the row period (timecode frames per sample): a known rate within 0.05% (a whole
/// number of timecode frames per row or rows per frame: 30 on 60, 29.97 on 29.97, 59.94 on 29.97; the
/// NTSC rates; the usual integer rates) is taken exactly; otherwise the measured rate is kept (a phone
/// that records at 59.90 Hz on a 60 fps timecode stays 59.90 Hz, resampled downstream, instead of
/// being read as 60 Hz with rows dropped as duplicates).
double snap_fps(double timecode_fps, double period_frames) {
  const double raw = timecode_fps / period_frames;
  std::vector<double> known;
  for (int k = 1; k <= 8; ++k) known.push_back(timecode_fps / k), known.push_back(timecode_fps * k);
  for (double r : {24.0, 25.0, 30.0, 48.0, 50.0, 60.0, 90.0, 100.0, 120.0, 240.0}) known.push_back(r);
  for (double r : {24.0, 30.0, 60.0, 120.0}) known.push_back(r * 1000.0 / 1001.0);
  double best = raw, dist = 5e-4;
  for (double c : known) {
    const double d = std::abs(raw - c) / c;
    if (d <= dist) best = c, dist = d;
  }
  return best;
}

/// Weights within this distance of [0, 1] are clamped in strict mode (float noise).
constexpr double kStrictWeightTolerance = 1e-3;
/// Rotation columns are angles in radians: |value| <= pi.
constexpr double kMaxRotation = 3.14159265358979323846;
/// Samples a take may have beyond 4x its rows (timecode jumps), e.g. 10 minutes at 60 Hz.
constexpr int64_t kMaxExtraSamples = 36000;
/// A day of timecode, for the wrap at midnight.
constexpr double kSecondsPerDay = 24 * 3600.0;

/// Lines of the file ("\n" or "\r\n"); trailing blank lines dropped, inner blank lines rejected.
struct Lines {
  std::vector<std::string> lines;
  bool last_terminated = true;
};

Lines split_csv_lines(const std::string& bytes, const std::string& name) {
  Lines out;
  size_t pos = 0;
  while (pos < bytes.size()) {
    size_t nl = bytes.find('\n', pos);
    std::string line;
    if (nl == std::string::npos) {
      line = bytes.substr(pos);
      pos = bytes.size();
      out.last_terminated = false;
    } else {
      line = bytes.substr(pos, nl - pos);
      pos = nl + 1;
    }
    if (!line.empty() && line.back() == '\r') line.pop_back();
    out.lines.push_back(std::move(line));
  }
  size_t n = out.lines.size();
  while (n > 0 && trim(out.lines[n - 1]).empty()) --n;
  if (n < out.lines.size()) {
    out.last_terminated = true;
    out.lines.resize(n);
  }
  for (size_t i = 0; i < n; ++i)
    if (trim(out.lines[i]).empty()) throw FormatError(name, static_cast<int64_t>(i + 1), "blank line");
  if (n == 0) throw FormatError(name, 1, "empty file, expected a Live Link Face CSV header");
  return out;
}

/// The header mapped onto canonical shapes and rotations.
struct HeaderMap {
  std::string header;
  std::vector<Column> cols;
  std::vector<int> shape_col = std::vector<int>(kArkitCount, -1);
  std::vector<int> rot_col = std::vector<int>(9, -1);
  int timecode_col = -1, count_col = -1;
  int n_shapes = 0, n_rot = 0;
};

HeaderMap map_header(std::string header, const std::string& name) {
  // A UTF-8 BOM was stripped (and UTF-16 converted) by text_as_utf8 before the lines were split.
  HeaderMap h;
  h.header = header;
  const std::vector<std::string> names = split_cells(header);
  std::vector<std::string> unknown;
  for (size_t c = 0; c < names.size(); ++c) {
    const std::string& n = names[c];
    const std::string low = to_lower(n);
    Column col{ColumnKind::kShape, -1, n};
    int* slot = nullptr;
    if (low == "timecode") {
      col.kind = ColumnKind::kTimecode;
      slot = &h.timecode_col;
    } else if (low == "blendshapecount") {
      col.kind = ColumnKind::kCount;
      slot = &h.count_col;
    } else {
      const auto& rots = llf_rotation_names();
      for (size_t r = 0; r < rots.size(); ++r)
        if (to_lower(rots[r]) == low) {
          col.kind = ColumnKind::kRotation;
          col.index = static_cast<int>(r);
          slot = &h.rot_col[r];
        }
      if (!slot) {
        col.index = arkit_index(n);
        if (col.index < 0) {
          unknown.push_back(quote(n));
          h.cols.push_back(col);
          continue;
        }
        slot = &h.shape_col[static_cast<size_t>(col.index)];
      }
    }
    if (*slot >= 0)
      throw FormatError(name, 1,
                        "duplicate column " + quote(n) + " (same as column " +
                            quote(names[static_cast<size_t>(*slot)]) + ")");
    *slot = static_cast<int>(c);
    h.cols.push_back(col);
  }
  // A file without its header row starts with data: say so instead of listing numbers as columns.
  if (!names.empty() && unknown.size() == names.size()) {
    const std::string& first = names[0];
    const bool timecode =
        first.find(':') != std::string::npos && first.find_first_not_of("0123456789:.") == std::string::npos;
    char* end = nullptr;
    std::strtod(first.c_str(), &end);
    const bool number = end != first.c_str() && *end == '\0';
    if (timecode || number)
      throw FormatError(
          name, 1,
          "no header row: line 1 starts with data (" + quote(first) +
              "); a Live Link Face CSV starts with the header Timecode,BlendShapeCount,EyeBlinkLeft,...");
  }
  if (!unknown.empty()) {
    std::string list;
    for (const auto& u : unknown) list += (list.empty() ? "" : ", ") + u;
    throw FormatError(name, 1,
                      "unknown column(s) " + list +
                          "; expected Timecode, BlendShapeCount, ARKit shapes and " + "head/eye rotations");
  }
  if (h.timecode_col < 0) throw FormatError(name, 1, "no 'Timecode' column in header " + quote(header));
  for (int c : h.shape_col) h.n_shapes += c >= 0;
  for (int c : h.rot_col) h.n_rot += c >= 0;
  if (h.n_shapes == 0) throw FormatError(name, 1, "no ARKit blendshape columns in header");
  if (h.n_rot != 0 && h.n_rot != 9) {
    std::string missing;
    for (size_t r = 0; r < 9; ++r)
      if (h.rot_col[r] < 0) missing += (missing.empty() ? "" : ", ") + quote(llf_rotation_names()[r]);
    throw FormatError(name, 1, "rotation columns incomplete: missing " + missing);
  }
  return h;
}

/// The data rows as read, in file order: position in timecode frames, and values unless the row is a
/// tracking-loss row.
struct RawRows {
  std::vector<double> pos;            ///< timecode frames (midnight wraps unrolled)
  std::vector<int64_t> line;          ///< file line
  std::vector<std::string> timecode;  ///< the cell as written
  std::vector<bool> lost;             ///< tracking-loss row (no values)
  std::vector<float> w;               ///< rows * 52 (0 where absent or lost)
  std::vector<float> r;               ///< rows * 9 when the file has rotations
};

/// True for a tracking-loss row: BlendShapeCount 0 and no values, written as 2 cells (Timecode,
/// BlendShapeCount: what Live Link Face exports) or as a full row whose other cells are empty or 0.
bool is_tracking_loss(const std::vector<std::string>& cells, const HeaderMap& h) {
  if (h.count_col < 0 || h.cols.size() <= 2) return false;
  const bool short_row = cells.size() == 2 && ((h.timecode_col == 0 && h.count_col == 1) ||
                                               (h.timecode_col == 1 && h.count_col == 0));
  if (!short_row && cells.size() != h.cols.size()) return false;
  long long v = -1;
  if (!parse_int_cell(cells[static_cast<size_t>(h.count_col)], v) || v != 0) return false;
  if (short_row) return true;
  for (size_t c = 0; c < cells.size(); ++c) {
    if (static_cast<int>(c) == h.timecode_col || static_cast<int>(c) == h.count_col || cells[c].empty())
      continue;
    float x = 1;
    if (!parse_float_cell(cells[c], x) || x != 0.0f) return false;
  }
  return true;
}

RawRows parse_rows(const Lines& in, const HeaderMap& h, const std::string& name,
                   const LlfReadOptions& options, LlfRepairs& repairs) {
  const size_t T = in.lines.size() - 1;
  const double tolerance = options.strict ? kStrictWeightTolerance : options.weight_tolerance;
  RawRows rows;
  rows.pos.resize(T);
  rows.line.resize(T);
  rows.timecode.resize(T);
  rows.lost.assign(T, false);
  rows.w.assign(T * kArkitCount, 0.0f);
  if (h.n_rot) rows.r.assign(T * 9, 0.0f);
  for (size_t t = 0; t < T; ++t) {
    const int64_t line_no = static_cast<int64_t>(t) + 2;
    const std::string& line = in.lines[t + 1];
    const std::vector<std::string> cells = split_cells(line);
    rows.line[t] = line_no;
    const bool lost = !options.strict && is_tracking_loss(cells, h);
    if (cells.size() != h.cols.size() && !lost) {
      const bool truncated = t + 1 == T && !in.last_terminated && cells.size() < h.cols.size();
      throw FormatError(name, line_no,
                        std::string(truncated ? "truncated last line: " : "wrong number of cells: ") +
                            std::to_string(cells.size()) + " cells, header has " +
                            std::to_string(h.cols.size()) + " (row " + quote(line) + ")");
    }
    rows.lost[t] = lost;
    for (size_t c = 0; c < cells.size(); ++c) {
      const Column& col = h.cols[c];  // a short tracking-loss row holds the first two columns
      if (lost && col.kind != ColumnKind::kTimecode) continue;
      const std::string& cell = cells[c];
      auto bad = [&](const std::string& what) {
        return FormatError(name, line_no, "column " + quote(col.name) + ": " + what + ", got " + quote(cell));
      };
      switch (col.kind) {
        case ColumnKind::kTimecode: {
          std::string why;
          if (!parse_timecode(cell, options.timecode_fps, rows.pos[t], why))
            throw bad("malformed timecode (" + why + ")");
          rows.timecode[t] = cell;
          break;
        }
        case ColumnKind::kCount: {
          long long v = 0;
          if (!parse_int_cell(cell, v)) throw bad("expected an integer");
          if (!lost && v != h.n_shapes + h.n_rot)
            throw bad("BlendShapeCount should equal the " + std::to_string(h.n_shapes) + " shape + " +
                      std::to_string(h.n_rot) + " rotation columns present (" +
                      std::to_string(h.n_shapes + h.n_rot) + ")");
          break;
        }
        case ColumnKind::kShape: {
          float v = 0;
          if (!parse_float_cell(cell, v)) throw bad("expected a number");
          if (!std::isfinite(v)) throw bad("expected a finite number");
          if (v < -tolerance || v > 1.0 + tolerance) {
            char tol[32];
            std::snprintf(tol, sizeof(tol), "%g", tolerance);
            throw bad(options.strict ? std::string("ARKit weight outside [0, 1]")
                                     : "ARKit weight outside [0, 1] by more than the tolerance " +
                                           std::string(tol) + " (data.weight_tolerance)");
          }
          if (v < 0.0f || v > 1.0f) {
            ++repairs.clamped[static_cast<size_t>(col.index)];
            v = std::min(1.0f, std::max(0.0f, v));
          }
          rows.w[t * kArkitCount + static_cast<size_t>(col.index)] = v;
          break;
        }
        case ColumnKind::kRotation: {
          float v = 0;
          if (!parse_float_cell(cell, v)) throw bad("expected a number");
          if (!std::isfinite(v)) throw bad("expected a finite number");
          if (std::abs(v) > kMaxRotation) throw bad("rotation outside [-pi, pi] radians");
          rows.r[t * 9 + static_cast<size_t>(col.index)] = v;
          break;
        }
      }
    }
  }
  // Unroll wraps at midnight (23:59:59:FF -> 00:00:00:FF): a drop of almost a day is a wrap.
  const double day = kSecondsPerDay * options.timecode_fps;
  double offset = 0;
  for (size_t t = 1; t < T; ++t) {
    if (rows.pos[t] + offset < rows.pos[t - 1] - 0.5 * day) offset += day;
    rows.pos[t] += offset;
  }
  return rows;
}

/// Median of the positive deltas between consecutive rows (timecode frames per sample); 0 if none.
double median_period(const RawRows& rows) {
  std::vector<double> deltas;
  for (size_t t = 1; t < rows.pos.size(); ++t) {
    const double d = rows.pos[t] - rows.pos[t - 1];
    if (d > 0) deltas.push_back(d);
  }
  if (deltas.empty()) return 0;
  std::nth_element(deltas.begin(), deltas.begin() + static_cast<std::ptrdiff_t>((deltas.size() - 1) / 2),
                   deltas.end());
  return deltas[(deltas.size() - 1) / 2];
}

/// The row period refined from the median: the mean of the deltas within half a median of it (gaps,
/// repeats and jitter left out). Deltas telescope, so the mean is exact to the timecode's resolution
/// over the take (the median of quantised deltas is not: 1.001 or 1.002 for a 59.90 Hz take).
double refined_period(const RawRows& rows, double median) {
  double sum = 0;
  int64_t n = 0;
  for (size_t t = 1; t < rows.pos.size(); ++t) {
    const double d = rows.pos[t] - rows.pos[t - 1];
    if (std::abs(d - median) <= 0.5 * median) sum += d, ++n;
  }
  return n > 0 ? sum / static_cast<double>(n) : median;
}

/// Today's strict checks of the time axis: increasing, every delta within half a sample of the median.
void check_strict_axis(const RawRows& rows, double median, const std::string& name) {
  for (size_t t = 1; t < rows.pos.size(); ++t) {
    const double dlt = rows.pos[t] - rows.pos[t - 1];
    if (!(dlt > 0))
      throw FormatError(name, rows.line[t],
                        "column 'Timecode': timecode " + quote(rows.timecode[t]) +
                            (dlt < 0 ? " goes backwards" : " repeats") + " (previous row " +
                            quote(rows.timecode[t - 1]) + ")");
  }
  for (size_t t = 1; t < rows.pos.size(); ++t) {
    const double dlt = rows.pos[t] - rows.pos[t - 1];
    if (std::abs(dlt - median) > 0.5 * median) {
      char buf[160];
      std::snprintf(buf, sizeof(buf), "%.3f timecode frames after %s, but the take advances %.3f per row",
                    dlt, quote(rows.timecode[t - 1]).c_str(), median);
      throw FormatError(name, rows.line[t],
                        "column 'Timecode': inconsistent timecode delta at " + quote(rows.timecode[t]) +
                            ": " + buf + " (dropped or duplicated frames)");
    }
  }
}

/// Fills samples [a + 1, b - 1] of `v` (row stride `d`) between the tracked samples a and b: cubic
/// Catmull-Rom through a-1, a, b, b+1 (when those are tracked) where every filled value stays in
/// [lo, hi], else linear. Returns true when cubic was used for every channel.
bool fill_gap(std::vector<float>& v, size_t d, int64_t a, int64_t b, const std::vector<bool>& tracked,
              float lo, float hi) {
  const int64_t n = static_cast<int64_t>(tracked.size());
  const bool cubic_ok =
      a - 1 >= 0 && b + 1 < n && tracked[static_cast<size_t>(a - 1)] && tracked[static_cast<size_t>(b + 1)];
  bool all_cubic = cubic_ok;
  const double span = static_cast<double>(b - a);
  for (size_t c = 0; c < d; ++c) {
    const auto at = [&](int64_t k) { return static_cast<double>(v[static_cast<size_t>(k) * d + c]); };
    const double p1 = at(a), p2 = at(b);
    bool use_cubic = cubic_ok;
    std::vector<double> cubic;
    if (cubic_ok) {
      // Tangents from the neighbours, scaled to the gap's parameterisation (u in [0, 1] over span).
      const double m1 = (p2 - at(a - 1)) / (span + 1) * span, m2 = (at(b + 1) - p1) / (span + 1) * span;
      for (int64_t k = a + 1; k < b; ++k) {
        const double u = static_cast<double>(k - a) / span, u2 = u * u, u3 = u2 * u;
        const double x =
            (2 * u3 - 3 * u2 + 1) * p1 + (u3 - 2 * u2 + u) * m1 + (-2 * u3 + 3 * u2) * p2 + (u3 - u2) * m2;
        if (!(x >= lo && x <= hi)) use_cubic = false;
        cubic.push_back(x);
      }
    }
    all_cubic = all_cubic && use_cubic;
    for (int64_t k = a + 1; k < b; ++k) {
      const double u = static_cast<double>(k - a) / span;
      const double x = use_cubic ? cubic[static_cast<size_t>(k - a - 1)] : p1 + (p2 - p1) * u;
      v[static_cast<size_t>(k) * d + c] = static_cast<float>(x);
    }
  }
  return all_cubic;
}

/// Places the rows on the true time axis, drops duplicates, finds and repairs gaps (see the header).
LlfTake repair_time_axis(RawRows& rows, const HeaderMap& h, const std::string& name,
                         const LlfReadOptions& options, LlfRepairs& repairs) {
  const size_t R = rows.pos.size();
  const double median = median_period(rows);
  LlfTake take;
  take.timecode_fps = options.timecode_fps;
  take.fps = median > 0 ? snap_fps(options.timecode_fps, refined_period(rows, median)) : options.timecode_fps;
  if (options.strict) check_strict_axis(rows, median, name);
  // Timecode frames per sample at the take's rate: rows are placed on this grid.
  const double step = median > 0 ? options.timecode_fps / take.fps : 0;

  // Sample index of every row; drop rows that repeat a sample; backwards is an error.
  std::vector<int64_t> k(R, 0);
  std::vector<bool> keep(R, true);
  int64_t last_k = -1;
  size_t last_row = 0;
  for (size_t t = 0; t < R; ++t) {
    // Backwards by more than half a sample is an error; less is a repeated sample (jitter).
    if (t > 0 && rows.pos[t] < rows.pos[last_row] - 0.5 * median)
      throw FormatError(name, rows.line[t],
                        "column 'Timecode': timecode " + quote(rows.timecode[t]) +
                            " goes backwards (previous row " + quote(rows.timecode[last_row]) + ")");
    // Strict: the checks above passed, every row is the next sample (the reader's original model).
    k[t] = options.strict ? static_cast<int64_t>(t)
           : step > 0     ? static_cast<int64_t>(std::llround((rows.pos[t] - rows.pos[0]) / step))
                          : 0;
    if (t > 0 && k[t] <= last_k) {
      keep[t] = false;
      if (rows.lost[t])
        ++repairs.tracking_loss_rows;
      else if (rows.lost[last_row])  // a tracked row replaces a tracking-loss row on the same sample
        keep[last_row] = false, keep[t] = true, ++repairs.tracking_loss_rows;
      else
        ++repairs.duplicate_rows;
      if (keep[t]) last_row = t;
      continue;
    }
    last_k = k[t];
    last_row = t;
  }
  const int64_t N = last_k + 1;
  // Missing samples come from dropped frames (a few per jump); a jump that adds more than this is
  // not one take (and would need unbounded memory).
  const int64_t max_samples = 4 * static_cast<int64_t>(R) + kMaxExtraSamples;
  if (N > max_samples)
    throw FormatError(
        name, rows.line[R - 1],
        "column 'Timecode': timecode " + quote(rows.timecode[R - 1]) + " is " + std::to_string(N - 1) +
            " samples after the first row " + quote(rows.timecode[0]) + " but the file has only " +
            std::to_string(R) +
            " rows: timecode jumps this large are not dropped frames (several takes in one file?)");
  std::vector<bool> tracked(static_cast<size_t>(N), false);
  std::vector<int64_t> line_of(static_cast<size_t>(N), 0);
  std::vector<float> w(static_cast<size_t>(N) * kArkitCount, 0.0f), r;
  if (h.n_rot) r.assign(static_cast<size_t>(N) * 9, 0.0f);
  std::vector<double> times(static_cast<size_t>(N), 0.0);
  std::vector<bool> lost_at(static_cast<size_t>(N), false);
  for (size_t t = 0; t < R; ++t) {
    if (!keep[t]) continue;
    const size_t s = static_cast<size_t>(k[t]);
    times[s] = rows.pos[t] / options.timecode_fps;
    line_of[s] = rows.line[t];
    if (rows.lost[t]) {
      lost_at[s] = true;
      ++repairs.tracking_loss_rows;
      continue;
    }
    tracked[s] = true;
    std::copy_n(rows.w.begin() + static_cast<std::ptrdiff_t>(t * kArkitCount), kArkitCount,
                w.begin() + static_cast<std::ptrdiff_t>(s * kArkitCount));
    if (h.n_rot)
      std::copy_n(rows.r.begin() + static_cast<std::ptrdiff_t>(t * 9), 9,
                  r.begin() + static_cast<std::ptrdiff_t>(s * 9));
  }
  if (std::find(tracked.begin(), tracked.end(), true) == tracked.end())
    throw FormatError(name, rows.line[0], "no tracked rows (every row is a tracking-loss row)");

  // Gaps: maximal runs of untracked samples.
  take.valid.assign(static_cast<size_t>(N), true);
  int64_t seg_begin = 0;
  for (int64_t s = 0; s < N;) {
    if (tracked[static_cast<size_t>(s)]) {
      ++s;
      continue;
    }
    int64_t e = s;
    while (e < N && !tracked[static_cast<size_t>(e)]) ++e;
    LlfGap g;
    g.frame = s;
    g.frames = e - s;
    g.line = e < N ? line_of[static_cast<size_t>(e)] : 0;
    for (int64_t q = s; q < e; ++q) g.tracking_loss_rows += lost_at[static_cast<size_t>(q)] ? 1 : 0;
    repairs.dropped_frames += g.frames - g.tracking_loss_rows;
    const int64_t a = s - 1, b = e;  // tracked neighbours (a < 0 or b == N at the ends)
    for (int64_t q = s; q < e; ++q)
      times[static_cast<size_t>(q)] =
          a >= 0 ? times[static_cast<size_t>(a)] + static_cast<double>(q - a) * step / options.timecode_fps
                 : times[static_cast<size_t>(b)] - static_cast<double>(b - q) * step / options.timecode_fps;
    if (a < 0 || b >= N) {  // leading/trailing: hold the nearest tracked sample
      const int64_t src = a < 0 ? b : a;
      for (int64_t q = s; q < e; ++q) {
        std::copy_n(w.begin() + src * kArkitCount, kArkitCount, w.begin() + q * kArkitCount);
        if (h.n_rot) std::copy_n(r.begin() + src * 9, 9, r.begin() + q * 9);
      }
    } else {
      const bool cubic = fill_gap(w, kArkitCount, a, b, tracked, 0.0f, 1.0f);
      if (h.n_rot)
        fill_gap(r, 9, a, b, tracked, static_cast<float>(-kMaxRotation), static_cast<float>(kMaxRotation));
      g.action = cubic ? "cubic" : "linear";
    }
    if (g.frames <= options.max_gap_frames) {
      if (a < 0 || b >= N) g.action = "held";
      repairs.filled_frames += g.frames;
    } else {
      g.action = options.mask_gaps ? "masked" : "split";
      repairs.invalid_frames += g.frames;
      for (int64_t q = s; q < e; ++q) take.valid[static_cast<size_t>(q)] = false;
      if (!options.mask_gaps) {
        if (s > seg_begin) take.segments.push_back({seg_begin, s});
        seg_begin = e;
      }
    }
    repairs.gaps.push_back(g);
    s = e;
  }
  if (N > seg_begin) take.segments.push_back({seg_begin, N});

  take.weights = torch::from_blob(w.data(), {N, kArkitCount}, torch::kFloat32).clone();
  if (h.n_rot) take.rotations = torch::from_blob(r.data(), {N, 9}, torch::kFloat32).clone();
  take.times = std::move(times);
  return take;
}

}  // namespace llf_csv_detail

int64_t LlfRepairs::clamped_total() const {
  int64_t n = 0;
  for (int64_t c : clamped) n += c;
  return n;
}

bool LlfRepairs::empty() const {
  return clamped_total() == 0 && tracking_loss_rows == 0 && duplicate_rows == 0 && gaps.empty();
}

nlohmann::json llf_repairs_json(const LlfRepairs& r, double fps) {
  nlohmann::json clamped = nlohmann::json::object();
  for (size_t i = 0; i < r.clamped.size() && i < arkit_names().size(); ++i)
    if (r.clamped[i] > 0) clamped[arkit_names()[i]] = r.clamped[i];
  nlohmann::json gaps = nlohmann::json::array();
  for (const auto& g : r.gaps)
    gaps.push_back({{"frame", g.frame},
                    {"frames", g.frames},
                    {"seconds", fps > 0 ? static_cast<double>(g.frame) / fps : 0.0},
                    {"line", g.line},
                    {"tracking_loss_rows", g.tracking_loss_rows},
                    {"action", g.action}});
  return {{"clamped", clamped},
          {"clamped_total", r.clamped_total()},
          {"tracking_loss_rows", r.tracking_loss_rows},
          {"duplicate_rows", r.duplicate_rows},
          {"rows_removed", r.rows_removed()},
          {"dropped_frames", r.dropped_frames},
          {"filled_frames", r.filled_frames},
          {"invalid_frames", r.invalid_frames},
          {"gaps", gaps}};
}

LlfTake parse_llf_csv(const std::string& bytes, const std::string& name, const LlfReadOptions& options) {
  namespace d = llf_csv_detail;
  if (!(options.timecode_fps > 0) || !std::isfinite(options.timecode_fps))
    throw FormatError(name, 0,
                      "timecode fps must be positive, got " + quote(std::to_string(options.timecode_fps)));
  if (!(options.weight_tolerance >= 0) || options.max_gap_frames < 0)
    throw FormatError(name, 0, "weight tolerance and max gap frames must be >= 0");
  if (bytes.empty()) throw FormatError(name, 1, "empty file, expected a Live Link Face CSV header");
  const d::Lines lines = d::split_csv_lines(text_as_utf8(bytes, name), name);  // UTF-16 from Excel too
  const d::HeaderMap header = d::map_header(lines.lines[0], name);
  if (lines.lines.size() < 2) throw FormatError(name, 1, "header only, no data rows");
  LlfRepairs repairs;
  d::RawRows rows = d::parse_rows(lines, header, name, options, repairs);
  LlfTake take = d::repair_time_axis(rows, header, name, options, repairs);

  take.present.assign(kArkitCount, false);
  for (int i = 0; i < kArkitCount; ++i)
    take.present[static_cast<size_t>(i)] = header.shape_col[static_cast<size_t>(i)] >= 0;
  if (options.swap_jaw_mouth_lr) {
    std::vector<int64_t> perm(kArkitCount);
    for (int i = 0; i < kArkitCount; ++i) perm[static_cast<size_t>(i)] = i;
    for (const auto& [l, r] :
         {std::pair<const char*, const char*>{"jawLeft", "jawRight"}, {"mouthLeft", "mouthRight"}}) {
      const size_t a = static_cast<size_t>(arkit_index(l)), b = static_cast<size_t>(arkit_index(r));
      std::swap(perm[a], perm[b]);
      const bool tmp = take.present[a];
      take.present[a] = take.present[b];
      take.present[b] = tmp;
      std::swap(repairs.clamped[a], repairs.clamped[b]);
    }
    take.weights = take.weights.index_select(1, torch::tensor(perm, torch::kInt64));
  }
  take.weights = take.weights.contiguous();
  take.repairs = std::move(repairs);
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

}  // namespace phonemenet
