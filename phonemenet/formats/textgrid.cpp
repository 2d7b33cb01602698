// Praat TextGrid reader (long and short format, one tokenizer) and writer.
#include "phonemenet/formats/textgrid.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <sstream>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {
namespace textgrid_detail {

/// Interval boundaries may disagree by this much (seconds) and still count as touching.
constexpr double kTimeTolerance = 1e-6;

/// UTF-8 text of the file: strips a UTF-8 BOM, converts UTF-16 LE/BE with BOM (core/bytes.h).
std::string to_utf8(const std::string& bytes, const std::string& name) {
  return text_as_utf8(bytes, name);
}

enum class TokenKind { kString, kNumber, kFlag };

struct Token {
  TokenKind kind;
  std::string text;  // string contents, number spelling or flag
  double number = 0;
  int64_t line = 0;
};

const char* kind_name(TokenKind k) {
  switch (k) {
    case TokenKind::kString:
      return "a quoted string";
    case TokenKind::kNumber:
      return "a number";
    case TokenKind::kFlag:
      return "<exists>/<absent>";
  }
  return "?";
}

/// Keeps only quoted strings, numbers and <exists>/<absent>; labels such as `xmin =`, `item [1]:`
/// and `intervals: size =` are skipped, as are `!` comments.
std::vector<Token> tokenize(const std::string& text, const std::string& name) {
  std::vector<Token> tokens;
  int64_t line = 1;
  size_t i = 0;
  const size_t n = text.size();
  auto is_space = [](char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v';
  };
  while (i < n) {
    const char c = text[i];
    if (c == '\n') {
      ++line;
      ++i;
    } else if (is_space(c)) {
      ++i;
    } else if (c == '"') {
      const int64_t start_line = line;
      std::string s;
      ++i;
      while (true) {
        if (i >= n)
          throw FormatError(name, start_line,
                            "unterminated quoted string starting " + quote("\"" + s) +
                                " (quotes are unbalanced: an earlier string may lack its closing quote)");
        if (text[i] == '"') {
          if (i + 1 < n && text[i + 1] == '"') {
            s += '"';
            i += 2;
            continue;
          }
          ++i;
          break;
        }
        if (text[i] == '\n') ++line;
        s += text[i++];
      }
      tokens.push_back({TokenKind::kString, std::move(s), 0, start_line});
    } else if (c == '!') {
      while (i < n && text[i] != '\n') ++i;
    } else if (c == '[') {
      while (i < n && text[i] != ']' && text[i] != '\n') ++i;
      if (i < n && text[i] == ']') ++i;
    } else {
      size_t j = i;
      while (j < n && !is_space(text[j]) && text[j] != '"' && text[j] != '[') ++j;
      std::string word = text.substr(i, j - i);
      i = j;
      if (word == "<exists>" || word == "<absent>") {
        tokens.push_back({TokenKind::kFlag, word, 0, line});
        continue;
      }
      const char f = word[0];
      const bool numeric_start =
          (f >= '0' && f <= '9') ||
          ((f == '-' || f == '+' || f == '.') && word.size() > 1 &&
           ((word[1] >= '0' && word[1] <= '9') || (word[1] == '.' && word.size() > 2)));
      if (!numeric_start) continue;  // a label
      double v = 0;
      const char* b = word.data() + (f == '+' ? 1 : 0);
      const char* e = word.data() + word.size();
      auto r = std::from_chars(b, e, v);
      if (r.ec != std::errc() || r.ptr != e || !std::isfinite(v))
        throw FormatError(name, line, "malformed number " + quote(word));
      tokens.push_back({TokenKind::kNumber, std::move(word), v, line});
    }
  }
  return tokens;
}

class Reader {
 public:
  Reader(std::vector<Token> tokens, std::string name) : tokens_(std::move(tokens)), name_(std::move(name)) {}

  const Token& next(TokenKind kind, const std::string& what) {
    if (pos_ >= tokens_.size()) {
      const int64_t line = tokens_.empty() ? 1 : tokens_.back().line;
      throw FormatError(name_, line, "truncated file: expected " + what + " (" + kind_name(kind) + ")");
    }
    const Token& t = tokens_[pos_++];
    if (t.kind != kind)
      throw FormatError(name_, t.line,
                        "expected " + what + " (" + kind_name(kind) + "), got " +
                            (t.kind == TokenKind::kString ? quote("\"" + t.text + "\"") : quote(t.text)));
    return t;
  }
  double number(const std::string& what) { return next(TokenKind::kNumber, what).number; }
  std::string string(const std::string& what) { return next(TokenKind::kString, what).text; }
  int64_t count(const std::string& what) {
    const Token& t = next(TokenKind::kNumber, what);
    if (t.number < 0 || t.number != std::floor(t.number) || t.number > 1e12)
      throw FormatError(name_, t.line, what + ": expected a count, got " + quote(t.text));
    return static_cast<int64_t>(t.number);
  }
  int64_t line() const {
    if (pos_ < tokens_.size()) return tokens_[pos_].line;
    return tokens_.empty() ? 1 : tokens_.back().line;
  }
  bool done() const { return pos_ >= tokens_.size(); }
  const Token& peek() const { return tokens_[pos_]; }

 private:
  std::vector<Token> tokens_;
  std::string name_;
  size_t pos_ = 0;
};

std::string num(double v) {
  char buf[64];
  auto r = std::to_chars(buf, buf + sizeof(buf), v);
  return std::string(buf, r.ptr);
}

std::string quoted(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"') out += '"';
    out += c;
  }
  return out + "\"";
}

}  // namespace textgrid_detail

TextGrid parse_textgrid(const std::string& bytes, const std::string& name) {
  namespace d = textgrid_detail;
  if (bytes.empty()) throw FormatError(name, 1, "empty file, expected a Praat TextGrid");
  d::Reader in(d::tokenize(d::to_utf8(bytes, name), name), name);
  const int64_t type_line = in.line();
  const std::string type = in.string("file type \"ooTextFile\"");
  if (type != "ooTextFile" && type != "ooTextFile short")
    throw FormatError(name, type_line, "file type must be \"ooTextFile\", got " + quote(type));
  const int64_t class_line = in.line();
  const std::string cls = in.string("object class \"TextGrid\"");
  if (cls != "TextGrid")
    throw FormatError(name, class_line, "object class must be \"TextGrid\", got " + quote(cls));

  TextGrid tg;
  const int64_t grid_line = in.line();
  tg.xmin = in.number("TextGrid xmin");
  tg.xmax = in.number("TextGrid xmax");
  if (tg.xmax < tg.xmin)
    throw FormatError(
        name, grid_line,
        "TextGrid xmax " + quote(d::num(tg.xmax)) + " is before xmin " + quote(d::num(tg.xmin)));
  const int64_t flag_line = in.line();
  const std::string flag = in.next(d::TokenKind::kFlag, "tiers? <exists>").text;
  int64_t ntiers = 0;
  if (flag == "<exists>") ntiers = in.count("number of tiers");
  (void)flag_line;
  for (int64_t k = 0; k < ntiers; ++k) {
    TextGridTier tier;
    const std::string tier_no = "tier " + std::to_string(k + 1);
    const int64_t tier_line = in.line();
    const std::string tclass = in.string(tier_no + " class");
    if (tclass == "IntervalTier") {
      tier.is_interval = true;
    } else if (tclass == "TextTier") {
      tier.is_interval = false;
    } else {
      throw FormatError(name, tier_line,
                        tier_no + ": class must be \"IntervalTier\" or \"TextTier\", got " + quote(tclass));
    }
    tier.name = in.string(tier_no + " name");
    const std::string label = tier_no + " " + quote(tier.name);
    const int64_t range_line = in.line();
    tier.xmin = in.number(label + " xmin");
    tier.xmax = in.number(label + " xmax");
    if (tier.xmax < tier.xmin)
      throw FormatError(
          name, range_line,
          label + ": xmax " + quote(d::num(tier.xmax)) + " is before xmin " + quote(d::num(tier.xmin)));
    if (tier.xmin < tg.xmin - d::kTimeTolerance || tier.xmax > tg.xmax + d::kTimeTolerance)
      throw FormatError(name, range_line,
                        label + ": range [" + d::num(tier.xmin) + ", " + d::num(tier.xmax) +
                            "] lies outside the TextGrid's [" + d::num(tg.xmin) + ", " + d::num(tg.xmax) +
                            "]");
    const int64_t count = in.count(label + (tier.is_interval ? " interval count" : " point count"));
    for (int64_t i = 0; i < count; ++i) {
      const int64_t item_line = in.line();
      if (tier.is_interval) {
        const std::string what = label + " interval " + std::to_string(i + 1);
        TextGridInterval iv;
        iv.xmin = in.number(what + " xmin");
        iv.xmax = in.number(what + " xmax");
        iv.text = in.string(what + " text");
        const std::string span = "[" + d::num(iv.xmin) + ", " + d::num(iv.xmax) + "]";
        if (iv.xmax < iv.xmin) throw FormatError(name, item_line, what + " " + span + " goes backwards");
        if (iv.xmin < tier.xmin - d::kTimeTolerance || iv.xmax > tier.xmax + d::kTimeTolerance)
          throw FormatError(name, item_line,
                            what + " " + span + " lies outside the tier's [" + d::num(tier.xmin) + ", " +
                                d::num(tier.xmax) + "]");
        const double prev_end = tier.intervals.empty() ? tier.xmin : tier.intervals.back().xmax;
        const std::string prev = tier.intervals.empty()
                                     ? "the tier start " + d::num(tier.xmin)
                                     : "the end of interval " + std::to_string(i) + " at " + d::num(prev_end);
        if (iv.xmin < prev_end - d::kTimeTolerance)
          throw FormatError(name, item_line, what + " " + span + " overlaps " + prev);
        if (iv.xmin > prev_end + d::kTimeTolerance)
          throw FormatError(name, item_line, what + " " + span + " leaves a gap after " + prev);
        tier.intervals.push_back(std::move(iv));
      } else {
        const std::string what = label + " point " + std::to_string(i + 1);
        TextGridPoint p;
        p.time = in.number(what + " time");
        p.mark = in.string(what + " mark");
        if (p.time < tier.xmin - d::kTimeTolerance || p.time > tier.xmax + d::kTimeTolerance)
          throw FormatError(name, item_line,
                            what + " at " + d::num(p.time) + " lies outside the tier's [" +
                                d::num(tier.xmin) + ", " + d::num(tier.xmax) + "]");
        if (!tier.points.empty() && !(p.time > tier.points.back().time))
          throw FormatError(name, item_line,
                            what + " at " + d::num(p.time) + " is not after point " + std::to_string(i) +
                                " at " + d::num(tier.points.back().time));
        tier.points.push_back(std::move(p));
      }
    }
    if (tier.is_interval && !tier.intervals.empty() &&
        std::abs(tier.intervals.back().xmax - tier.xmax) > d::kTimeTolerance)
      throw FormatError(name, in.line(),
                        label + ": the last interval ends at " + d::num(tier.intervals.back().xmax) +
                            ", leaving a gap before the tier end " + d::num(tier.xmax));
    tg.tiers.push_back(std::move(tier));
  }
  if (!in.done()) {
    const auto& t = in.peek();
    throw FormatError(name, t.line,
                      "unexpected data after the last of " + std::to_string(ntiers) + " tier(s): " +
                          quote(t.kind == d::TokenKind::kString ? "\"" + t.text + "\"" : t.text));
  }
  return tg;
}

TextGrid read_textgrid(const std::string& path) {
  return parse_textgrid(read_file_bytes(path), path);
}

std::string encode_textgrid(const TextGrid& tg, bool short_format) {
  namespace d = textgrid_detail;
  std::string o = "File type = \"ooTextFile\"\nObject class = \"TextGrid\"\n\n";
  if (short_format) {
    o += d::num(tg.xmin) + "\n" + d::num(tg.xmax) + "\n";
    if (tg.tiers.empty()) return o + "<absent>\n";
    o += "<exists>\n" + std::to_string(tg.tiers.size()) + "\n";
    for (const auto& t : tg.tiers) {
      o += std::string(t.is_interval ? "\"IntervalTier\"" : "\"TextTier\"") + "\n" + d::quoted(t.name) +
           "\n" + d::num(t.xmin) + "\n" + d::num(t.xmax) + "\n";
      if (t.is_interval) {
        o += std::to_string(t.intervals.size()) + "\n";
        for (const auto& iv : t.intervals)
          o += d::num(iv.xmin) + "\n" + d::num(iv.xmax) + "\n" + d::quoted(iv.text) + "\n";
      } else {
        o += std::to_string(t.points.size()) + "\n";
        for (const auto& p : t.points) o += d::num(p.time) + "\n" + d::quoted(p.mark) + "\n";
      }
    }
    return o;
  }
  o += "xmin = " + d::num(tg.xmin) + " \nxmax = " + d::num(tg.xmax) + " \n";
  if (tg.tiers.empty()) return o + "tiers? <absent> \n";
  o += "tiers? <exists> \nsize = " + std::to_string(tg.tiers.size()) + " \nitem []: \n";
  for (size_t k = 0; k < tg.tiers.size(); ++k) {
    const auto& t = tg.tiers[k];
    o += "    item [" + std::to_string(k + 1) + "]:\n";
    o += "        class = " + std::string(t.is_interval ? "\"IntervalTier\"" : "\"TextTier\"") + " \n";
    o += "        name = " + d::quoted(t.name) + " \n";
    o += "        xmin = " + d::num(t.xmin) + " \n";
    o += "        xmax = " + d::num(t.xmax) + " \n";
    if (t.is_interval) {
      o += "        intervals: size = " + std::to_string(t.intervals.size()) + " \n";
      for (size_t i = 0; i < t.intervals.size(); ++i) {
        const auto& iv = t.intervals[i];
        o += "        intervals [" + std::to_string(i + 1) + "]:\n";
        o += "            xmin = " + d::num(iv.xmin) + " \n";
        o += "            xmax = " + d::num(iv.xmax) + " \n";
        o += "            text = " + d::quoted(iv.text) + " \n";
      }
    } else {
      o += "        points: size = " + std::to_string(t.points.size()) + " \n";
      for (size_t i = 0; i < t.points.size(); ++i) {
        o += "        points [" + std::to_string(i + 1) + "]:\n";
        o += "            number = " + d::num(t.points[i].time) + " \n";
        o += "            mark = " + d::quoted(t.points[i].mark) + " \n";
      }
    }
  }
  return o;
}

void write_textgrid(const std::string& path, const TextGrid& tg, bool short_format) {
  write_file_bytes(path, encode_textgrid(tg, short_format));
}

const TextGridTier* TextGrid::find_tier(const std::string& kind) const {
  namespace d = textgrid_detail;
  const std::string want = to_lower(kind);
  for (const auto& t : tiers)
    if (to_lower(t.name) == want) return &t;
  const std::string suffix = " - " + want;
  for (const auto& t : tiers) {
    const std::string n = to_lower(t.name);
    if (n.size() > suffix.size() && n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0)
      return &t;
  }
  return nullptr;
}

bool is_silence_label(const std::string& label) {
  size_t a = 0, b = label.size();
  auto sp = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; };
  while (a < b && sp(label[a])) ++a;
  while (b > a && sp(label[b - 1])) --b;
  const std::string s = to_lower(label.substr(a, b - a));
  return s.empty() || s == "sil" || s == "sp" || s == "spn" || s == "<eps>";
}

}  // namespace phonemenet
