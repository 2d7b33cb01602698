// Live Link Face CSV reader/writer and BEAT JSON reader: fixtures, round trips, errors (repairs of real
// captures: test_llf_repairs.cpp).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/beat_json.h"
#include "phonemenet/formats/llf_csv.h"
#include "tests/support.h"

namespace phonemenet {
namespace llf_csv_test_detail {

int idx(const char* name) {
  return arkit_index(name);
}

float at(const torch::Tensor& w, int64_t t, const char* name) {
  return w[t][idx(name)].item<float>();
}

/// A tiny valid take: 2 shapes at 30 Hz on a 60 fps timecode, rows 2..(n+1).
std::string tiny_csv(int rows = 4) {
  std::string s = "Timecode,BlendShapeCount,JawOpen,MouthClose\n";
  for (int k = 0; k < rows; ++k) {
    char buf[96];
    std::snprintf(buf, sizeof(buf), "00:00:01:%02d.000,2,0.%d,0.25\n", 2 * k, k);
    s += buf;
  }
  return s;
}

std::string replace_once(std::string s, const std::string& from, const std::string& to) {
  const auto p = s.find(from);
  EXPECT_NE(p, std::string::npos) << from;
  if (p != std::string::npos) s.replace(p, from.size(), to);
  return s;
}

std::string beat_frames(int n_frames, int n_weights, bool with_time) {
  std::string s = "{\"frames\": [";
  for (int t = 0; t < n_frames; ++t) {
    s += t ? ", {" : "{";
    s += "\"weights\": [";
    for (int k = 0; k < n_weights; ++k) s += (k ? "," : "") + std::to_string((k % 10) / 10.0 + t / 100.0);
    s += "]";
    if (with_time) s += ", \"time\": " + std::to_string(t / 60.0);
    s += ", \"rotation\": []}";
  }
  return s + "]}";
}

TEST(LlfCsv, ReadsRealLayoutTake) {
  // 63 columns as Live Link Face exports them: PascalCase, JawRight before JawLeft, MouthRight before
  // MouthLeft, 9 rotations, 30 Hz sampled on a 60 fps timecode (FF advances by 2, .fff jitters).
  const LlfTake take = read_llf_csv(test::test_data("llf/take_30hz_on_60tc.csv"));
  ASSERT_EQ(take.weights.sizes(), (std::vector<int64_t>{16, 52}));
  EXPECT_EQ(take.weights.dtype(), torch::kFloat32);
  ASSERT_EQ(take.present.size(), 52u);
  for (bool p : take.present) EXPECT_TRUE(p);
  ASSERT_TRUE(take.rotations.defined());
  EXPECT_EQ(take.rotations.sizes(), (std::vector<int64_t>{16, 9}));
  EXPECT_DOUBLE_EQ(take.fps, 30.0);
  EXPECT_DOUBLE_EQ(take.timecode_fps, 60.0);
  ASSERT_EQ(take.times.size(), 16u);
  EXPECT_NEAR(take.times[0], 12 * 3600 + 3 * 60 + 7 + 31.652 / 60, 1e-9);
  EXPECT_NEAR(take.times[15], 12 * 3600 + 3 * 60 + 8 + 1.651 / 60, 1e-9);  // crosses a second boundary
  for (size_t t = 1; t < take.times.size(); ++t)
    EXPECT_NEAR(take.times[t] - take.times[t - 1], 1.0 / 30, 1e-4);
  // Matched by name despite the order quirk: the file holds JawLeft=0.2, MouthLeft=0.1.
  for (int64_t t = 0; t < 16; ++t) {
    EXPECT_FLOAT_EQ(at(take.weights, t, "jawLeft"), 0.2f);
    EXPECT_FLOAT_EQ(at(take.weights, t, "jawRight"), 0.0f);
    EXPECT_FLOAT_EQ(at(take.weights, t, "mouthLeft"), 0.1f);
    EXPECT_FLOAT_EQ(at(take.weights, t, "mouthRight"), 0.0f);
    EXPECT_NEAR(at(take.weights, t, "jawOpen"), 0.05 + 0.4 * t / 15.0, 1e-7);
  }
  EXPECT_GE(take.weights.min().item<float>(), 0.0f);
  EXPECT_LE(take.weights.max().item<float>(), 1.0f);
  EXPECT_EQ(take.rotations.select(1, 0).abs().max().item<float>(), 0.0f);  // HeadYaw 0 in this take

  // The writer emits exactly this header.
  const std::string fixture = test::read_file(test::test_data("llf/take_30hz_on_60tc.csv"));
  const std::string written = encode_llf_csv(take.weights, 30, take.rotations);
  EXPECT_EQ(written.substr(0, written.find('\n')), fixture.substr(0, fixture.find('\n')));

  LlfReadOptions swap;
  swap.swap_jaw_mouth_lr = true;
  const LlfTake swapped = read_llf_csv(test::test_data("llf/take_30hz_on_60tc.csv"), swap);
  EXPECT_FLOAT_EQ(at(swapped.weights, 3, "jawRight"), 0.2f);
  EXPECT_FLOAT_EQ(at(swapped.weights, 3, "jawLeft"), 0.0f);
  EXPECT_FLOAT_EQ(at(swapped.weights, 3, "mouthRight"), 0.1f);
  EXPECT_FLOAT_EQ(at(swapped.weights, 3, "mouthLeft"), 0.0f);
  EXPECT_FLOAT_EQ(at(swapped.weights, 3, "jawOpen"), at(take.weights, 3, "jawOpen"));
}

TEST(LlfCsv, ReadsAlphabetical51VariantWithCrlf) {
  // FaceDiffuser-style: 51 alphabetical columns (no TongueOut), BlendShapeCount=51, no rotations,
  // a 30 fps timecode, CRLF line ends.
  LlfReadOptions opt;
  opt.timecode_fps = 30;
  const LlfTake take = read_llf_csv(test::test_data("llf/alphabetical_51.csv"), opt);
  ASSERT_EQ(take.weights.sizes(), (std::vector<int64_t>{10, 52}));
  EXPECT_FALSE(take.present[static_cast<size_t>(idx("tongueOut"))]);
  int present = 0;
  for (bool p : take.present) present += p;
  EXPECT_EQ(present, 51);
  EXPECT_FALSE(take.rotations.defined());
  EXPECT_DOUBLE_EQ(take.fps, 30.0);
  for (int64_t t = 0; t < 10; ++t) {
    EXPECT_FLOAT_EQ(at(take.weights, t, "jawOpen"), 0.5f);
    EXPECT_FLOAT_EQ(at(take.weights, t, "mouthLeft"), static_cast<float>(t / 20.0));
    EXPECT_FLOAT_EQ(at(take.weights, t, "tongueOut"), 0.0f);
    EXPECT_NEAR(take.times[static_cast<size_t>(t)], t / 30.0, 1e-12);
  }
  // Read at the 60 fps default, the same rows advance one frame each: a 60 Hz take.
  EXPECT_DOUBLE_EQ(read_llf_csv(test::test_data("llf/alphabetical_51.csv")).fps, 60.0);
}

TEST(LlfCsv, RoundTripIsExact) {
  torch::manual_seed(7);
  const int64_t T = 75;
  torch::Tensor w = torch::rand({T, 52});
  w[0].fill_(0.0);
  w[1].fill_(1.0);
  w[2][17] = 1e-8f;  // exponent notation
  w[3][5] = 0.1f;
  torch::Tensor rot = torch::randn({T, 9}) * 0.2;
  const double start = 12 * 3600 + 3 * 60 + 7.5;
  const std::vector<std::pair<double, double>> rates = {
      {30, 60}, {60, 60}, {25, 60}, {29.97, 29.97}, {59.94, 29.97}};
  for (const auto& [fps, tc_fps] : rates) {
    const std::string csv = encode_llf_csv(w, fps, rot, tc_fps, start);
    LlfReadOptions opt;
    opt.timecode_fps = tc_fps;
    const LlfTake back = parse_llf_csv(csv, "rt.csv", opt);
    EXPECT_TRUE(torch::equal(back.weights, w)) << fps;
    ASSERT_TRUE(back.rotations.defined());
    EXPECT_TRUE(torch::equal(back.rotations, rot)) << fps;
    EXPECT_DOUBLE_EQ(back.fps, fps);
    for (int64_t t = 0; t < T; ++t)
      EXPECT_NEAR(back.times[static_cast<size_t>(t)], start + t / fps, 6e-4 / tc_fps) << fps << " row " << t;
  }
  // Standard 63-column layout; no rotations given -> zeros, BlendShapeCount still 61.
  const std::string csv = encode_llf_csv(w, 30);
  const std::string header = csv.substr(0, csv.find('\n'));
  std::vector<std::string> cols;
  for (size_t p = 0, c; p <= header.size(); p = c + 1) {
    c = header.find(',', p);
    if (c == std::string::npos) c = header.size();
    cols.push_back(header.substr(p, c - p));
  }
  ASSERT_EQ(cols.size(), 63u);
  EXPECT_EQ(cols[0], "Timecode");
  EXPECT_EQ(cols[1], "BlendShapeCount");
  EXPECT_EQ(cols[17], "JawRight");
  EXPECT_EQ(cols[18], "JawLeft");
  EXPECT_EQ(cols[23], "MouthRight");
  EXPECT_EQ(cols[53], "TongueOut");
  EXPECT_EQ(cols[54], "HeadYaw");
  EXPECT_EQ(cols[62], "RightEyeRoll");
  EXPECT_EQ(csv.substr(csv.find('\n') + 1, 19), "00:00:00:00.000,61,");
  const LlfTake back = parse_llf_csv(csv, "rt.csv");
  EXPECT_TRUE(torch::equal(back.weights, w));
  EXPECT_EQ(back.rotations.abs().max().item<float>(), 0.0f);

  test::TempDir dir("llf");
  write_llf_csv(dir.file("a.csv"), w, 30, rot);
  EXPECT_TRUE(torch::equal(read_llf_csv(dir.file("a.csv")).weights, w));
  EXPECT_THROW(encode_llf_csv(torch::rand({3, 51}), 30), c10::Error);
  EXPECT_THROW(encode_llf_csv(torch::full({3, 52}, 1.5), 30), c10::Error);
  EXPECT_THROW(encode_llf_csv(torch::zeros({0, 52}), 30), c10::Error);
}

TEST(LlfCsv, TimecodeFormatting) {
  EXPECT_EQ(format_llf_timecode(12 * 3600 + 3 * 60 + 7 + 31.652 / 60), "12:03:07:31.652");
  EXPECT_EQ(format_llf_timecode(1.0 / 30), "00:00:00:02.000");
  EXPECT_EQ(format_llf_timecode(59.99999999), "00:01:00:00.000");  // carries into the next second
  EXPECT_EQ(format_llf_timecode(1.5, 30), "00:00:01:15.000");
}

TEST(LlfCsv, TinyNoiseIsClampedAndCellsMayHaveSpaces) {
  std::string s = replace_once(tiny_csv(), "0.0,0.25", "-0.0000003, 1.0000002 ");
  const LlfTake take = parse_llf_csv(s, "t.csv");
  EXPECT_EQ(at(take.weights, 0, "jawOpen"), 0.0f);
  EXPECT_EQ(at(take.weights, 0, "mouthClose"), 1.0f);
  EXPECT_DOUBLE_EQ(take.fps, 30.0);
  EXPECT_FALSE(take.rotations.defined());
  EXPECT_FALSE(take.present[0]);
  EXPECT_TRUE(take.present[static_cast<size_t>(idx("mouthClose"))]);
  // Any spelling arkit_index() knows, any case for Timecode/BlendShapeCount.
  const LlfTake alias = parse_llf_csv(
      "timecode,BLENDSHAPECOUNT,jawOpen,mouthSmile_L,EYEBLINKRIGHT\n00:00:00:00,3,0.5,0.25,1\n", "a.csv");
  EXPECT_EQ(at(alias.weights, 0, "jawOpen"), 0.5f);
  EXPECT_EQ(at(alias.weights, 0, "mouthSmileLeft"), 0.25f);
  EXPECT_EQ(at(alias.weights, 0, "eyeBlinkRight"), 1.0f);
  // A single row: no deltas, fps falls back to the timecode rate.
  EXPECT_DOUBLE_EQ(parse_llf_csv(tiny_csv(1), "t.csv").fps, 60.0);
  // Last line without a newline but complete is fine; trailing blank lines too.
  std::string no_nl = tiny_csv();
  no_nl.pop_back();
  EXPECT_EQ(parse_llf_csv(no_nl, "t.csv").weights.size(0), 4);
  EXPECT_EQ(parse_llf_csv(tiny_csv() + "\n\n", "t.csv").weights.size(0), 4);
}

// Excel's "Unicode text" saves a take as UTF-16 with a BOM: it reads like the UTF-8 file. A file
// whose header row was lost says so instead of listing its numbers as unknown columns.
TEST(LlfCsv, Utf16TakesReadAndAMissingHeaderIsNamed) {
  const std::string utf8 = tiny_csv();
  for (const bool le : {true, false}) {
    std::string utf16 = le ? "\xFF\xFE" : "\xFE\xFF";
    for (char c : utf8) {
      utf16 += le ? std::string{c, '\0'} : std::string{'\0', c};
    }
    const LlfTake a = parse_llf_csv(utf8, "a.csv"), b = parse_llf_csv(utf16, "b.csv");
    EXPECT_TRUE(torch::equal(a.weights, b.weights)) << (le ? "LE" : "BE");
  }
  const std::string headless = utf8.substr(utf8.find('\n') + 1);
  PN_EXPECT_THROW_WITH(parse_llf_csv(headless, "t.csv"), FormatError,
                       "t.csv:1: no header row: line 1 starts with data ('00:00:01:00.000')");
}

TEST(LlfCsv, BadInputNamesFileLineColumnAndCell) {
  const std::string ok = tiny_csv();
  // Row 3 (line 3 = second data row) is "00:00:01:02.000,2,0.1,0.25".
  PN_EXPECT_THROW_WITH(parse_llf_csv("", "t.csv"), FormatError, "t.csv:1: empty file");
  PN_EXPECT_THROW_WITH(parse_llf_csv("Timecode,BlendShapeCount,JawOpen\n", "t.csv"), FormatError,
                       "t.csv:1: header only");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "0.1"), "t.csv"), FormatError,
                       "t.csv:3: wrong number of cells: 3 cells, header has 4");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "0.1,0.25,0.3"), "t.csv"), FormatError,
                       "t.csv:3: wrong number of cells: 5 cells");
  std::string truncated = ok.substr(0, ok.size() - 6);  // last row cut to "00:00:01:06.000,2"
  truncated = truncated.substr(0, truncated.rfind(','));
  PN_EXPECT_THROW_WITH(parse_llf_csv(truncated, "t.csv"), FormatError, "t.csv:5: truncated last line");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "abc,0.25"), "t.csv"), FormatError,
                       "t.csv:3: column 'JawOpen': expected a number, got 'abc'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "0.1,0.25x"), "t.csv"), FormatError,
                       "t.csv:3: column 'MouthClose': expected a number, got '0.25x'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "0.1,"), "t.csv"), FormatError,
                       "t.csv:3: column 'MouthClose': expected a number, got ''");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "nan,0.25"), "t.csv"), FormatError,
                       "t.csv:3: column 'JawOpen': expected a finite number, got 'nan'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "0.1,inf"), "t.csv"), FormatError,
                       "t.csv:3: column 'MouthClose': expected a finite number, got 'inf'");
  PN_EXPECT_THROW_WITH(
      parse_llf_csv(replace_once(ok, "0.1,0.25", "1.5,0.25"), "t.csv"), FormatError,
      "t.csv:3: column 'JawOpen': ARKit weight outside [0, 1] by more than the tolerance 0.1 "
      "(data.weight_tolerance), got '1.5'");
  LlfReadOptions strict;
  strict.strict = true;
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "1.5,0.25"), "t.csv", strict), FormatError,
                       "t.csv:3: column 'JawOpen': ARKit weight outside [0, 1], got '1.5'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25", "-0.01,0.25"), "t.csv", strict),
                       FormatError, "got '-0.01'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "MouthClose", "jawOpen"), "t.csv"), FormatError,
                       "t.csv:1: duplicate column 'jawOpen' (same as column 'JawOpen')");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "Timecode,", "Timecode,timecode,"), "t.csv"),
                       FormatError, "t.csv:1: duplicate column 'timecode'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "MouthClose", "MouthCloze"), "t.csv"), FormatError,
                       "t.csv:1: unknown column(s) 'MouthCloze'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "Timecode", "Time"), "t.csv"), FormatError,
                       "unknown column(s) 'Time'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "Timecode,", "HeadYaw,Timecode,"), "t.csv"),
                       FormatError, "t.csv:1: rotation columns incomplete: missing 'HeadPitch'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(ok.substr(ok.find(',') + 1), "t.csv"), FormatError,
                       "t.csv:1: no 'Timecode' column in header 'BlendShapeCount,JawOpen,MouthClose'");
  PN_EXPECT_THROW_WITH(
      parse_llf_csv(replace_once(ok, "01:02.000,2,", "01:02.000,3,"), "t.csv"), FormatError,
      "t.csv:3: column 'BlendShapeCount': BlendShapeCount should equal the 2 shape + 0 rotation "
      "columns present (2), got '3'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "01:02.000,2,", "01:02.000,two,"), "t.csv"),
                       FormatError, "t.csv:3: column 'BlendShapeCount': expected an integer, got 'two'");
  // Timecodes.
  PN_EXPECT_THROW_WITH(
      parse_llf_csv(replace_once(ok, "00:00:01:02.000", "00:00:01"), "t.csv"), FormatError,
      "t.csv:3: column 'Timecode': malformed timecode (expected HH:MM:SS:FF.fff), got '00:00:01'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "00:00:01:02.000", "00:00:01:02.0x0"), "t.csv"),
                       FormatError, "t.csv:3: column 'Timecode': malformed timecode");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "00:00:01:02.000", "00:00:01:61.000"), "t.csv"),
                       FormatError, "got '00:00:01:61.000'");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "00:00:01:02.000", "00:61:01:02.000"), "t.csv"),
                       FormatError,
                       "t.csv:3: column 'Timecode': malformed timecode (minutes/seconds must be below 60)");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "00:00:01:04.000", "00:00:00:59.000"), "t.csv"),
                       FormatError,
                       "t.csv:4: column 'Timecode': timecode '00:00:00:59.000' goes backwards (previous row "
                       "'00:00:01:02.000')");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "00:00:01:04.000", "00:00:01:02.000"), "t.csv", strict),
                       FormatError, "t.csv:4: column 'Timecode': timecode '00:00:01:02.000' repeats");
  // A 30 Hz take (FF +2 per row) with a 10-frame jump: dropped frames.
  std::string jump = "Timecode,BlendShapeCount,JawOpen,MouthClose\n";
  for (int f : {0, 2, 4, 6, 16, 18, 20, 22}) {
    char buf[64];
    std::snprintf(buf, sizeof(buf), "00:00:03:%02d.000,2,0.5,0.5\n", f);
    jump += buf;
  }
  PN_EXPECT_THROW_WITH(parse_llf_csv(jump, "j.csv", strict), FormatError,
                       "j.csv:6: column 'Timecode': inconsistent timecode delta at '00:00:03:16.000': 10.000 "
                       "timecode frames after '00:00:03:06.000', but the take advances 2.000 per row");
  PN_EXPECT_THROW_WITH(parse_llf_csv(replace_once(ok, "0.1,0.25\n", "0.1,0.25\n\n"), "t.csv"), FormatError,
                       "t.csv:4: blank line");
  PN_EXPECT_THROW_WITH(read_llf_csv("/nonexistent/take.csv"), DataError, "/nonexistent/take.csv");
}

// ---------------------------------------------------------------------------------------------
// BEAT JSON

TEST(BeatJson, Reads51AlphabeticalAnd52) {
  const BeatTake take = parse_beat_json(beat_frames(3, 51, true), "b.json");
  ASSERT_EQ(take.weights.sizes(), (std::vector<int64_t>{3, 52}));
  EXPECT_DOUBLE_EQ(take.fps, 60.0);
  EXPECT_FALSE(take.present[static_cast<size_t>(idx("tongueOut"))]);
  const auto& order = arkit_beat_order();
  for (int64_t t = 0; t < 3; ++t)
    for (size_t k = 0; k < order.size(); ++k)
      EXPECT_FLOAT_EQ(take.weights[t][arkit_index(order[k])].item<float>(),
                      static_cast<float>((k % 10) / 10.0 + t / 100.0));
  EXPECT_FLOAT_EQ(at(take.weights, 0, "tongueOut"), 0.0f);
  EXPECT_NEAR(take.times[2], 2 / 60.0, 1e-6);

  const BeatTake t52 = parse_beat_json(beat_frames(2, 52, false), "b.json", 30);
  for (bool p : t52.present) EXPECT_TRUE(p);
  const auto& alpha = arkit_alphabetical_order();
  const size_t tongue =
      static_cast<size_t>(std::find(alpha.begin(), alpha.end(), "tongueOut") - alpha.begin());
  EXPECT_FLOAT_EQ(at(t52.weights, 1, "tongueOut"), static_cast<float>((tongue % 10) / 10.0 + 0.01));
  EXPECT_DOUBLE_EQ(t52.times[1], 1 / 30.0);

  const BeatTake named = parse_beat_json(
      R"({"names": ["JawOpen", "mouthClose"], "frames": [{"weights": [0.5, 0.25]}, {"weights": [1, 0]}]})",
      "n.json");
  EXPECT_FLOAT_EQ(at(named.weights, 0, "jawOpen"), 0.5f);
  EXPECT_FLOAT_EQ(at(named.weights, 0, "mouthClose"), 0.25f);
  EXPECT_FLOAT_EQ(at(named.weights, 1, "jawOpen"), 1.0f);
  int present = 0;
  for (bool p : named.present) present += p;
  EXPECT_EQ(present, 2);

  test::TempDir dir("beat");
  test::write_file(dir.file("x.json"), beat_frames(4, 51, true));
  EXPECT_EQ(read_beat_json(dir.file("x.json")).weights.size(0), 4);
}

TEST(BeatJson, BadInput) {
  std::string wrong = beat_frames(3, 51, true);
  const auto second = wrong.find("{\"weights\": [", 20);
  wrong.replace(second, 13 + 9, "{\"weights\": [");  // drop the first value "0.01," of frame 1
  PN_EXPECT_THROW_WITH(parse_beat_json(wrong, "b.json"), FormatError,
                       "b.json: frames[1]: expected 51 weights, got 50");
  PN_EXPECT_THROW_WITH(parse_beat_json(beat_frames(1, 50, true), "b.json"), FormatError,
                       "b.json: frames[0]: expected 51 or 52 weights, got 50");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"frames": [{"weights": [0.1, "x"]}]})", "b.json"), FormatError,
                       "frames[0]: expected 51 or 52 weights, got 2");
  PN_EXPECT_THROW_WITH(
      parse_beat_json(R"({"names": ["jawOpen", "mouthClose"], "frames": [{"weights": [0.1, "x"]}]})",
                      "b.json"),
      FormatError, "b.json: frames[0].weights[1]: expected a number, got '\"x\"'");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"names": ["jawOpen"], "frames": [{"weights": [NaN]}]})", "b.json"),
                       FormatError, "b.json@");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"names": ["jawOpen"], "frames": [{"weights": [1.5]}]})", "b.json"),
                       FormatError,
                       "b.json: frames[0].weights[0] (jawOpen): ARKit weight outside [0, 1], got '1.5'");
  PN_EXPECT_THROW_WITH(
      parse_beat_json(R"({"names": ["jawOpen"], "frames": [{"weights": [1e999]}]})", "b.json"), FormatError,
      "b.json: invalid JSON");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"names": ["jawOpen", "JawOpen"], "frames": []})", "b.json"),
                       FormatError, "names[1]: duplicate ARKit name 'JawOpen'");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"names": ["jawOpen", "blink"], "frames": []})", "b.json"),
                       FormatError, "names[1]: unknown ARKit name 'blink'");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"frames": []})", "b.json"), FormatError, "\"frames\" is empty");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"frame": []})", "b.json"), FormatError,
                       "missing \"frames\" array");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"frames": [)", "b.json"), FormatError, "b.json@");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"names": ["jawOpen"], "frames": [{"weights": [0], "time": 0.5},
                                          {"weights": [0], "time": 0.5}]})",
                                       "b.json"),
                       FormatError, "frames[1].time: '0.5' does not increase (previous '0.5')");
  PN_EXPECT_THROW_WITH(parse_beat_json(R"({"names": ["jawOpen"], "frames": [{"weights": [0], "time": 0.5},
                                          {"weights": [0]}]})",
                                       "b.json"),
                       FormatError, "frames[1]: missing \"time\"");
}

}  // namespace llf_csv_test_detail
}  // namespace phonemenet
