// Praat TextGrid reader/writer: MFA long format, short format, TextTier, quoting, UTF-16,
// exact round trips, and one FormatError (file:line + offending values) per kind of bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/textgrid.h"
#include "tests/support.h"

namespace phonemenet {
namespace textgrid_test_detail {

/// 1-based line of the first occurrence of `needle` in `text`.
int64_t line_of(const std::string& text, const std::string& needle) {
  const auto p = text.find(needle);
  EXPECT_NE(p, std::string::npos) << needle;
  return 1 +
         static_cast<int64_t>(std::count(text.begin(), text.begin() + static_cast<std::ptrdiff_t>(p), '\n'));
}

std::string tg_replace(std::string s, const std::string& from, const std::string& to) {
  const auto p = s.find(from);
  EXPECT_NE(p, std::string::npos) << from;
  if (p != std::string::npos) s.replace(p, from.size(), to);
  return s;
}

void expect_same(const TextGrid& a, const TextGrid& b) {
  EXPECT_EQ(a.xmin, b.xmin);
  EXPECT_EQ(a.xmax, b.xmax);
  ASSERT_EQ(a.tiers.size(), b.tiers.size());
  for (size_t k = 0; k < a.tiers.size(); ++k) {
    const auto &x = a.tiers[k], &y = b.tiers[k];
    EXPECT_EQ(x.name, y.name);
    EXPECT_EQ(x.is_interval, y.is_interval);
    EXPECT_EQ(x.xmin, y.xmin);
    EXPECT_EQ(x.xmax, y.xmax);
    ASSERT_EQ(x.intervals.size(), y.intervals.size());
    for (size_t i = 0; i < x.intervals.size(); ++i) {
      EXPECT_EQ(x.intervals[i].xmin, y.intervals[i].xmin);
      EXPECT_EQ(x.intervals[i].xmax, y.intervals[i].xmax);
      EXPECT_EQ(x.intervals[i].text, y.intervals[i].text);
    }
    ASSERT_EQ(x.points.size(), y.points.size());
    for (size_t i = 0; i < x.points.size(); ++i) {
      EXPECT_EQ(x.points[i].time, y.points[i].time);
      EXPECT_EQ(x.points[i].mark, y.points[i].mark);
    }
  }
}

std::string utf16(const std::string& ascii_or_utf8, bool little_endian) {
  // Enough for the fixture: decode UTF-8 (1-3 byte sequences) and emit UTF-16 with a BOM.
  std::string out = little_endian ? std::string("\xFF\xFE") : std::string("\xFE\xFF");
  for (size_t i = 0; i < ascii_or_utf8.size();) {
    const auto c = static_cast<unsigned char>(ascii_or_utf8[i]);
    uint32_t cp = c;
    size_t len = 1;
    if (c >= 0xE0) {
      cp = c & 0x0F;
      len = 3;
    } else if (c >= 0xC0) {
      cp = c & 0x1F;
      len = 2;
    }
    for (size_t k = 1; k < len; ++k)
      cp = (cp << 6) | (static_cast<unsigned char>(ascii_or_utf8[i + k]) & 0x3F);
    i += len;
    const char lo = static_cast<char>(cp & 0xFF), hi = static_cast<char>(cp >> 8);
    out += little_endian ? std::string{lo, hi} : std::string{hi, lo};
  }
  return out;
}

TEST(TextGrid, ReadsMfaLongFormatWithSpeakerTiers) {
  const std::string path = test::test_data("textgrid/mfa_long_two_speakers.TextGrid");
  const TextGrid tg = read_textgrid(path);
  EXPECT_EQ(tg.xmin, 0.0);
  EXPECT_EQ(tg.xmax, 1.5);
  ASSERT_EQ(tg.tiers.size(), 4u);
  const TextGridTier* words = tg.find_tier("words");
  const TextGridTier* phones = tg.find_tier("Phones");
  ASSERT_NE(words, nullptr);
  ASSERT_NE(phones, nullptr);
  EXPECT_EQ(words->name, "spk1 - words");
  EXPECT_EQ(phones->name, "spk1 - phones");
  EXPECT_EQ(tg.find_tier("spk2 - phones"), &tg.tiers[3]);
  EXPECT_EQ(tg.find_tier("tones"), nullptr);
  EXPECT_EQ(tg.find_tier("ords"), nullptr);
  ASSERT_EQ(words->intervals.size(), 4u);
  EXPECT_EQ(words->intervals[1].text, "hello");
  EXPECT_EQ(words->intervals[1].xmin, 0.25);
  EXPECT_EQ(words->intervals[1].xmax, 0.61);
  ASSERT_EQ(phones->intervals.size(), 10u);
  EXPECT_EQ(phones->intervals[2].text, "AH0");
  // Phones tile the words: every word boundary is a phone boundary.
  EXPECT_EQ(phones->intervals.front().xmin, words->intervals.front().xmin);
  EXPECT_EQ(phones->intervals.back().xmax, words->intervals.back().xmax);
  EXPECT_TRUE(is_silence_label(words->intervals[0].text));
  EXPECT_TRUE(is_silence_label(tg.tiers[3].intervals[0].text));  // "sil"
  EXPECT_FALSE(is_silence_label(phones->intervals[1].text));
  // The writer reproduces MFA's long format byte for byte.
  EXPECT_EQ(encode_textgrid(tg), test::read_file(path));
}

TEST(TextGrid, ReadsShortFormatQuotesNewlinesPointsUtf8) {
  const std::string path = test::test_data("textgrid/short_with_points.TextGrid");
  const std::string bytes = test::read_file(path);
  const TextGrid tg = parse_textgrid(bytes, "s.TextGrid");
  ASSERT_EQ(tg.tiers.size(), 2u);
  const TextGridTier& words = tg.tiers[0];
  EXPECT_TRUE(words.is_interval);
  ASSERT_EQ(words.intervals.size(), 3u);
  EXPECT_EQ(words.intervals[0].text, "say \"cheese\"");
  EXPECT_EQ(words.intervals[1].text, "two\nlines");
  EXPECT_TRUE(is_silence_label(words.intervals[2].text));  // "sp"
  const TextGridTier& events = tg.tiers[1];
  EXPECT_FALSE(events.is_interval);
  ASSERT_EQ(events.points.size(), 2u);
  EXPECT_EQ(events.points[0].time, 0.5);
  EXPECT_EQ(events.points[1].mark, "caf\xC3\xA9");
  EXPECT_EQ(tg.find_tier("events"), &events);
  EXPECT_EQ(encode_textgrid(tg, true), bytes);  // short writer reproduces the file
  // Long <-> short, UTF-8 BOM, UTF-16 LE/BE with BOM all read the same.
  expect_same(parse_textgrid(encode_textgrid(tg), "l"), tg);
  expect_same(parse_textgrid("\xEF\xBB\xBF" + bytes, "bom"), tg);
  expect_same(parse_textgrid(utf16(bytes, true), "le"), tg);
  expect_same(parse_textgrid(utf16(bytes, false), "be"), tg);
  PN_EXPECT_THROW_WITH(parse_textgrid(utf16(bytes, true) + "x", "odd"), FormatError, "odd@");
}

TEST(TextGrid, RoundTripIsExactForAwkwardNumbers) {
  TextGrid tg;
  tg.xmin = 0.1;
  tg.xmax = 0.1 + 1.0 / 3.0 + 2.0 / 7.0;
  TextGridTier t;
  t.name = "phones";
  t.xmin = tg.xmin;
  t.xmax = tg.xmax;
  t.intervals.push_back({tg.xmin, 0.1 + 1.0 / 3.0, ""});
  t.intervals.push_back({0.1 + 1.0 / 3.0, 0.1 + 1.0 / 3.0, "Z"});  // zero length
  t.intervals.push_back({0.1 + 1.0 / 3.0, tg.xmax, "\"q\" \"\""});
  tg.tiers.push_back(t);
  TextGridTier p;
  p.name = "marks";
  p.is_interval = false;
  p.xmin = tg.xmin;
  p.xmax = tg.xmax;
  p.points.push_back({0.123456789012345678, "a"});
  tg.tiers.push_back(p);
  TextGridTier empty;
  empty.name = "empty words";
  empty.xmin = tg.xmin;
  empty.xmax = tg.xmax;
  tg.tiers.push_back(empty);
  for (bool short_format : {false, true})
    expect_same(parse_textgrid(encode_textgrid(tg, short_format), "rt"), tg);
  TextGrid none;
  none.xmax = 2;
  expect_same(parse_textgrid(encode_textgrid(none), "none"), none);
  expect_same(parse_textgrid(encode_textgrid(none, true), "none"), none);
  test::TempDir dir("tg");
  write_textgrid(dir.file("a.TextGrid"), tg);
  expect_same(read_textgrid(dir.file("a.TextGrid")), tg);
}

TEST(TextGrid, SilenceLabels) {
  for (const char* s : {"", " ", "sil", "SIL", " sp ", "spn", "<eps>", "\tsil\n"})
    EXPECT_TRUE(is_silence_label(s)) << s;
  for (const char* s : {"a", "AH0", "silence", "s p", "<unk>"}) EXPECT_FALSE(is_silence_label(s)) << s;
}

TEST(TextGrid, BadInputNamesLineAndValues) {
  const std::string ok = test::read_file(test::test_data("textgrid/mfa_long_two_speakers.TextGrid"));
  const std::string f = "g.TextGrid";
  auto at_line = [&](const std::string& text, const std::string& needle) {
    return f + ":" + std::to_string(line_of(text, needle)) + ": ";
  };
  {  // overlap: interval 3 of the words tier starts at 0.6 < 0.61
    const std::string bad =
        tg_replace(ok, "            xmin = 0.61 \n            xmax = 1.12 \n            text = \"world\"",
                   "            xmin = 0.6 \n            xmax = 1.12 \n            text = \"world\"");
    PN_EXPECT_THROW_WITH(
        parse_textgrid(bad, f), FormatError,
        at_line(bad, "xmin = 0.6 ") +
            "tier 1 'spk1 - words' interval 3 [0.6, 1.12] overlaps the end of interval 2 at 0.61");
  }
  {  // gap
    const std::string bad =
        tg_replace(ok, "            xmin = 0.61 \n            xmax = 1.12 \n            text = \"world\"",
                   "            xmin = 0.62 \n            xmax = 1.12 \n            text = \"world\"");
    PN_EXPECT_THROW_WITH(parse_textgrid(bad, f), FormatError,
                         at_line(bad, "xmin = 0.62 ") +
                             "tier 1 'spk1 - words' interval 3 [0.62, 1.12] leaves a gap " +
                             "after the end of interval 2 at 0.61");
  }
  {  // backwards
    const std::string bad = tg_replace(ok, "xmax = 0.31 ", "xmax = 0.2 ");
    PN_EXPECT_THROW_WITH(parse_textgrid(bad, f), FormatError,
                         at_line(bad, "xmin = 0.25 \n            xmax = 0.2 ") +
                             "tier 2 'spk1 - phones' interval 2 [0.25, 0.2] goes backwards");
  }
  {  // outside the tier
    const std::string bad = tg_replace(ok, "            xmin = 1.2 \n            xmax = 1.5 ",
                                       "            xmin = 1.2 \n            xmax = 1.75 ");
    PN_EXPECT_THROW_WITH(
        parse_textgrid(bad, f), FormatError,
        at_line(bad, "xmin = 1.2 ") +
            "tier 4 'spk2 - phones' interval 3 [1.2, 1.75] lies outside the tier's [0, 1.5]");
  }
  {  // the first interval starts after the tier start
    const std::string bad = tg_replace(ok, "            xmin = 0 \n            xmax = 0.25 ",
                                       "            xmin = 0.01 \n            xmax = 0.25 ");
    PN_EXPECT_THROW_WITH(parse_textgrid(bad, f), FormatError, "leaves a gap after the tier start 0");
  }
  {  // the last interval stops short of the tier end
    std::string bad = tg_replace(ok, "            xmin = 1.2 \n            xmax = 1.5 ",
                                 "            xmin = 1.2 \n            xmax = 1.4 ");
    PN_EXPECT_THROW_WITH(
        parse_textgrid(bad, f), FormatError,
        "tier 4 'spk2 - phones': the last interval ends at 1.4, leaving a gap before the tier end 1.5");
  }
  {  // a tier outside the grid
    const std::string bad = tg_replace(ok, "name = \"spk2 - words\" \n        xmin = 0 \n        xmax = 1.5 ",
                                       "name = \"spk2 - words\" \n        xmin = 0 \n        xmax = 1.6 ");
    PN_EXPECT_THROW_WITH(parse_textgrid(bad, f), FormatError,
                         "tier 3 'spk2 - words': range [0, 1.6] lies outside the TextGrid's [0, 1.5]");
  }
  PN_EXPECT_THROW_WITH(parse_textgrid("", f), FormatError, "g.TextGrid:1: empty file");
  PN_EXPECT_THROW_WITH(parse_textgrid(tg_replace(ok, "ooTextFile", "binaryFile"), f), FormatError,
                       "g.TextGrid:1: file type must be \"ooTextFile\", got 'binaryFile'");
  PN_EXPECT_THROW_WITH(parse_textgrid(tg_replace(ok, "\"TextGrid\"", "\"Sound\""), f), FormatError,
                       "g.TextGrid:2: object class must be \"TextGrid\", got 'Sound'");
  PN_EXPECT_THROW_WITH(parse_textgrid(ok.substr(0, ok.find("item [3]")), f), FormatError,
                       "truncated file: expected tier 3 class (a quoted string)");
  PN_EXPECT_THROW_WITH(parse_textgrid(tg_replace(ok, "size = 4 ", "size = 3 "), f), FormatError,
                       f + ":" + std::to_string(line_of(ok, "item [4]") + 1) +
                           ": unexpected data after the last of 3 tier(s): '\"IntervalTier\"'");
  PN_EXPECT_THROW_WITH(parse_textgrid(tg_replace(ok, "size = 4 ", "size = 2.5 "), f), FormatError,
                       "g.TextGrid:7: number of tiers: expected a count, got '2.5'");
  {
    const std::string bad = tg_replace(ok, "xmax = 0.7 ", "xmax = 0.7x ");
    PN_EXPECT_THROW_WITH(parse_textgrid(bad, f), FormatError,
                         at_line(bad, "0.7x") + "malformed number '0.7x'");
  }
  {
    const std::string bad = tg_replace(ok, "text = \"world\"", "text = 12");
    PN_EXPECT_THROW_WITH(parse_textgrid(bad, f), FormatError,
                         at_line(bad, "text = 12") +
                             "expected tier 1 'spk1 - words' interval 3 text (a quoted string), got '12'");
  }
  {
    const std::string bad = tg_replace(ok, "text = \"world\"", "text = \"world");
    PN_EXPECT_THROW_WITH(parse_textgrid(bad, f), FormatError, "unterminated quoted string starting");
    PN_EXPECT_THROW_WITH(parse_textgrid("File type = \"ooTextFile\"\nObject class = \"TextGrid\n0\n", f),
                         FormatError,
                         "g.TextGrid:2: unterminated quoted string starting '\"TextGrid\\n0\\n'");
  }
  PN_EXPECT_THROW_WITH(
      parse_textgrid(tg_replace(ok, "\"IntervalTier\"", "\"PointTier\""), f), FormatError,
      "g.TextGrid:10: tier 1: class must be \"IntervalTier\" or \"TextTier\", got 'PointTier'");
  PN_EXPECT_THROW_WITH(parse_textgrid(tg_replace(ok, "tiers? <exists> ", "tiers? exists "), f), FormatError,
                       "expected tiers? <exists> (<exists>/<absent>), got '4'");
  {  // points out of order
    const std::string s = test::read_file(test::test_data("textgrid/short_with_points.TextGrid"));
    const std::string bad = tg_replace(s, "1.25\n\"caf", "0.25\n\"caf");
    PN_EXPECT_THROW_WITH(
        parse_textgrid(bad, f), FormatError,
        at_line(bad, "0.25\n\"caf") + "tier 2 'events' point 2 at 0.25 is not after point 1 at 0.5");
    const std::string outside = tg_replace(s, "1.25\n\"caf", "2.5\n\"caf");
    PN_EXPECT_THROW_WITH(parse_textgrid(outside, f), FormatError,
                         "tier 2 'events' point 2 at 2.5 lies outside the tier's [0, 2.3]");
  }
  PN_EXPECT_THROW_WITH(read_textgrid("/nonexistent/a.TextGrid"), DataError, "/nonexistent/a.TextGrid");
}

}  // namespace textgrid_test_detail
}  // namespace phonemenet
