#pragma once
/// Praat TextGrid files (as written by Praat and the Montreal Forced Aligner): reader and writer.
///
/// Reads the long ("ooTextFile" with `xmin = ...`, `intervals [1]:`) and the short format with one
/// tokenizer: only double-quoted strings (`""` is a literal quote, newlines allowed inside), numbers
/// and `<exists>` matter, in a fixed order. UTF-8 (optional BOM) and UTF-16 LE/BE with BOM are read;
/// strings are returned as UTF-8. IntervalTier and TextTier are both supported.
#include <string>
#include <vector>

namespace phonemenet {

struct TextGridInterval {
  double xmin = 0, xmax = 0;  ///< seconds
  std::string text;           ///< label, UTF-8 ("" for silence in current MFA output)
};

struct TextGridPoint {
  double time = 0;  ///< seconds
  std::string mark;
};

struct TextGridTier {
  std::string name;
  bool is_interval = true;  ///< IntervalTier (intervals) or TextTier (points)
  double xmin = 0, xmax = 0;
  std::vector<TextGridInterval> intervals;
  std::vector<TextGridPoint> points;
};

struct TextGrid {
  double xmin = 0, xmax = 0;
  std::vector<TextGridTier> tiers;
  /// The tier of `kind` ("words", "phones", ...): a tier whose name equals `kind` (case-insensitive),
  /// else the first tier named "<speaker> - <kind>" (MFA multi-speaker output); nullptr if absent.
  const TextGridTier* find_tier(const std::string& kind) const;
};

/// Parses a TextGrid held in `bytes`; `name` is used in error messages.
/// Throws FormatError (file:line and offending values) on: a wrong file type or object class,
/// truncated input, non-numeric values, a tier count that disagrees with the tiers present, and
/// intervals that go backwards (xmax < xmin), overlap or leave gaps with their neighbours (1e-6 s
/// tolerance), or fall outside the tier's [xmin, xmax]; points out of order or outside the tier.
TextGrid parse_textgrid(const std::string& bytes, const std::string& name);
/// Reads the file at `path` and calls parse_textgrid().
TextGrid read_textgrid(const std::string& path);

/// Encodes in the long format the way MFA/Praat write it (4-space indents), or the short format.
/// Numbers are written in their shortest round-trip form, so parse(encode(tg)) == tg exactly.
std::string encode_textgrid(const TextGrid& tg, bool short_format = false);
/// Writes encode_textgrid() to `path`.
void write_textgrid(const std::string& path, const TextGrid& tg, bool short_format = false);

/// True for silence labels: "", "sil", "sp", "spn" and "<eps>" (case-insensitive, trimmed).
bool is_silence_label(const std::string& label);

}  // namespace phonemenet
