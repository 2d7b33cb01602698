// Live Link Face reader repair policy: the fixtures in tests/data/llf reproduce what real iPhone takes
// contain (tracking loss, dropped frames, weights slightly above 1, duplicated rows, timecode wraps);
// each reads with the expected repairs and counts, and strict mode refuses each one.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <string>
#include <vector>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/llf_csv.h"
#include "tests/support.h"

namespace phonemenet {
namespace llf_repairs_test_detail {

float at(const LlfTake& take, int64_t t, const char* name) {
  return take.weights[t][arkit_index(name)].item<float>();
}

LlfTake read(const char* fixture, const LlfReadOptions& o = {}) {
  return read_llf_csv(test::test_data(std::string("llf/") + fixture), o);
}

LlfReadOptions strict() {
  LlfReadOptions o;
  o.strict = true;
  return o;
}

}  // namespace llf_repairs_test_detail

using llf_repairs_test_detail::at;
using llf_repairs_test_detail::read;
using llf_repairs_test_detail::strict;

TEST(LlfRepairs, CleanTakeHasNoRepairs) {
  const LlfTake take = read("take_30hz_on_60tc.csv");
  EXPECT_TRUE(take.repairs.empty());
  EXPECT_EQ(take.repairs.clamped_total(), 0);
  ASSERT_EQ(take.segments.size(), 1u);
  EXPECT_EQ(take.segments[0], (std::pair<int64_t, int64_t>{0, 16}));
  EXPECT_EQ(take.valid, std::vector<bool>(16, true));
  // Strict reads a clean take identically.
  EXPECT_TRUE(torch::equal(take.weights, read("take_30hz_on_60tc.csv", strict()).weights));
}

TEST(LlfRepairs, TrackingLossRunSplitsTheTake) {
  // 30 rows at 30 Hz on a 60 fps timecode; rows 10..21 (lines 12..23) are tracking loss (2 cells).
  const LlfTake take = read("tracking_loss.csv");
  ASSERT_EQ(take.weights.size(0), 30);
  EXPECT_DOUBLE_EQ(take.fps, 30.0);
  EXPECT_EQ(take.repairs.tracking_loss_rows, 12);
  EXPECT_EQ(take.repairs.rows_removed(), 12);
  EXPECT_EQ(take.repairs.dropped_frames, 0);
  EXPECT_EQ(take.repairs.filled_frames, 0);
  EXPECT_EQ(take.repairs.invalid_frames, 12);
  ASSERT_EQ(take.repairs.gaps.size(), 1u);
  const LlfGap& g = take.repairs.gaps[0];
  EXPECT_EQ(g.frame, 10);
  EXPECT_EQ(g.frames, 12);
  EXPECT_EQ(g.line, 24);  // first tracked row after the run
  EXPECT_EQ(g.tracking_loss_rows, 12);
  EXPECT_EQ(g.action, "split");
  ASSERT_EQ(take.segments.size(), 2u);
  EXPECT_EQ(take.segments[0], (std::pair<int64_t, int64_t>{0, 10}));
  EXPECT_EQ(take.segments[1], (std::pair<int64_t, int64_t>{22, 30}));
  for (int64_t t = 0; t < 30; ++t) EXPECT_EQ(take.valid[static_cast<size_t>(t)], t < 10 || t >= 22) << t;
  // Tracked rows keep their values; placeholders in the gap are finite and in range.
  EXPECT_FLOAT_EQ(at(take, 9, "jawOpen"), 0.09f);
  EXPECT_FLOAT_EQ(at(take, 22, "jawOpen"), 0.22f);
  EXPECT_TRUE(torch::isfinite(take.weights).all().item<bool>());
  EXPECT_LE(take.rotations.abs().max().item<float>(), 0.17f + 1e-6f);
  // The time axis is uniform through the gap.
  EXPECT_NEAR(take.times[15] - take.times[9], 6.0 / 30, 1e-3);

  // Masked instead of split: one segment, the same invalid frames.
  LlfReadOptions mask;
  mask.mask_gaps = true;
  const LlfTake masked = read("tracking_loss.csv", mask);
  EXPECT_EQ(masked.segments.size(), 1u);
  EXPECT_EQ(masked.repairs.gaps[0].action, "masked");
  EXPECT_EQ(masked.valid, take.valid);
  // A generous max_gap_frames interpolates the run (linear data stays linear).
  LlfReadOptions wide;
  wide.max_gap_frames = 12;
  const LlfTake filled = read("tracking_loss.csv", wide);
  EXPECT_EQ(filled.repairs.filled_frames, 12);
  EXPECT_EQ(filled.repairs.gaps[0].action, "cubic");
  for (int64_t t = 10; t < 22; ++t) EXPECT_NEAR(at(filled, t, "jawOpen"), t / 100.0, 1e-5) << t;
  EXPECT_EQ(filled.valid, std::vector<bool>(30, true));

  PN_EXPECT_THROW_WITH(read("tracking_loss.csv", strict()), FormatError,
                       "tracking_loss.csv:12: wrong number of cells: 2 cells, header has 14");
}

TEST(LlfRepairs, DroppedFramesFourAndEighteenTimecodeFrames) {
  // Deltas of 4 (one sample missing, after line 7) and 18 (eight missing, after line 14).
  const LlfTake take = read("dropped_frames.csv");
  ASSERT_EQ(take.weights.size(0), 30);
  EXPECT_DOUBLE_EQ(take.fps, 30.0);
  EXPECT_EQ(take.repairs.dropped_frames, 9);
  EXPECT_EQ(take.repairs.rows_removed(), 0);
  ASSERT_EQ(take.repairs.gaps.size(), 2u);
  EXPECT_EQ(take.repairs.gaps[0].frame, 6);
  EXPECT_EQ(take.repairs.gaps[0].frames, 1);
  EXPECT_EQ(take.repairs.gaps[0].line, 8);
  EXPECT_EQ(take.repairs.gaps[0].action, "cubic");
  EXPECT_EQ(take.repairs.gaps[1].frame, 14);
  EXPECT_EQ(take.repairs.gaps[1].frames, 8);
  EXPECT_EQ(take.repairs.gaps[1].line, 15);
  EXPECT_EQ(take.repairs.gaps[1].action, "split");
  EXPECT_EQ(take.repairs.filled_frames, 1);
  EXPECT_EQ(take.repairs.invalid_frames, 8);
  EXPECT_NEAR(at(take, 6, "jawOpen"), 0.06, 1e-6);  // interpolated
  EXPECT_FLOAT_EQ(at(take, 13, "jawOpen"), 0.13f);
  EXPECT_FLOAT_EQ(at(take, 22, "jawOpen"), 0.22f);
  ASSERT_EQ(take.segments.size(), 2u);
  EXPECT_EQ(take.segments[1], (std::pair<int64_t, int64_t>{22, 30}));

  const nlohmann::json j = llf_repairs_json(take.repairs, take.fps);
  EXPECT_EQ(j["dropped_frames"], 9);
  EXPECT_EQ(j["gaps"].size(), 2u);
  EXPECT_EQ(j["gaps"][1]["frames"], 8);
  EXPECT_NEAR(j["gaps"][1]["seconds"].get<double>(), 14 / 30.0, 1e-9);

  PN_EXPECT_THROW_WITH(read("dropped_frames.csv", strict()), FormatError,
                       "dropped_frames.csv:8: column 'Timecode': inconsistent timecode delta at "
                       "'00:00:00:14.000': 4.000 timecode frames after '00:00:00:10.000', but the take "
                       "advances 2.000 per row (dropped or duplicated frames)");
}

TEST(LlfRepairs, WeightsSlightlyAboveOneAreClampedPerChannel) {
  const LlfTake take = read("out_of_range.csv");
  EXPECT_EQ(take.repairs.clamped_total(), 4);
  EXPECT_EQ(take.repairs.clamped[static_cast<size_t>(arkit_index("eyeLookOutLeft"))], 3);
  EXPECT_EQ(take.repairs.clamped[static_cast<size_t>(arkit_index("mouthClose"))], 1);
  EXPECT_EQ(at(take, 2, "eyeLookOutLeft"), 1.0f);
  EXPECT_EQ(at(take, 5, "eyeLookOutLeft"), 1.0f);
  EXPECT_EQ(at(take, 7, "mouthClose"), 0.0f);
  EXPECT_FLOAT_EQ(at(take, 1, "eyeLookOutLeft"), 0.9f);
  const nlohmann::json j = llf_repairs_json(take.repairs, take.fps);
  EXPECT_EQ(j["clamped"]["eyeLookOutLeft"], 3);
  EXPECT_EQ(j["clamped"]["mouthClose"], 1);
  EXPECT_EQ(j["clamped_total"], 4);
  EXPECT_TRUE(j["gaps"].empty());

  PN_EXPECT_THROW_WITH(read("out_of_range.csv", strict()), FormatError,
                       "out_of_range.csv:4: column 'EyeLookOutLeft': ARKit weight outside [0, 1], got "
                       "'1.0400'");
  // Beyond the tolerance is an error naming row and column, in both modes.
  const std::string bytes = test::read_file(test::test_data("llf/out_of_range.csv"));
  std::string far = bytes;
  far.replace(far.find("1.0400"), 6, "1.2000");
  PN_EXPECT_THROW_WITH(parse_llf_csv(far, "far.csv"), FormatError,
                       "far.csv:4: column 'EyeLookOutLeft': ARKit weight outside [0, 1] by more than the "
                       "tolerance 0.1 (data.weight_tolerance), got '1.2000'");
  LlfReadOptions tight;
  tight.weight_tolerance = 0.01;
  PN_EXPECT_THROW_WITH(parse_llf_csv(bytes, "t.csv", tight), FormatError, "t.csv:4: column 'EyeLookOutLeft'");
}

TEST(LlfRepairs, DuplicatedRowIsDroppedAndCounted) {
  const LlfTake take = read("duplicated_row.csv");
  ASSERT_EQ(take.weights.size(0), 8);
  EXPECT_EQ(take.repairs.duplicate_rows, 1);
  EXPECT_EQ(take.repairs.rows_removed(), 1);
  EXPECT_TRUE(take.repairs.gaps.empty());
  for (int64_t t = 0; t < 8; ++t) EXPECT_FLOAT_EQ(at(take, t, "jawOpen"), t / 100.0f);
  PN_EXPECT_THROW_WITH(read("duplicated_row.csv", strict()), FormatError,
                       "duplicated_row.csv:7: column 'Timecode': timecode '00:00:00:08.000' repeats");
}

// A phone that records at 59.90 Hz on a 60 fps timecode: every row is one timecode frame and a
// little more after the last (none repeats). The take keeps its true rate, with no row removed as
// a "duplicate" (reading it as 60 Hz would drop one every ~10 s and drift 50 ms over 30 s); 29.97 on a
// 30 fps timecode and a plain 60 Hz take still snap to their exact rates.
TEST(LlfRepairs, ATakeAt5990HzOnA60fpsTimecodeKeepsItsRate) {
  auto take_at = [](double rate, double timecode_fps, int rows) {
    std::string csv = "Timecode,BlendShapeCount";
    for (const std::string& n : arkit_names()) csv += "," + n;
    csv += "\n";
    for (int t = 0; t < rows; ++t) {
      csv += format_llf_timecode(3600.0 + t / rate, timecode_fps) + ",52";
      for (int k = 0; k < kArkitCount; ++k) csv += k == arkit_index("jawOpen") ? ",0.5" : ",0";
      csv += "\n";
    }
    LlfReadOptions o;
    o.timecode_fps = timecode_fps;
    return parse_llf_csv(csv, "take.csv", o);
  };
  const LlfTake slow = take_at(59.90, 60, 1797);  // 30 s
  EXPECT_NEAR(slow.fps, 59.90, 0.005);
  EXPECT_EQ(slow.weights.size(0), 1797);
  EXPECT_EQ(slow.repairs.duplicate_rows, 0);
  EXPECT_TRUE(slow.repairs.empty());
  EXPECT_EQ(take_at(30000.0 / 1001.0, 30, 300).fps, 30000.0 / 1001.0);
  const LlfTake exact = take_at(60, 60, 600);
  EXPECT_EQ(exact.fps, 60.0);
  EXPECT_TRUE(exact.repairs.empty());
  EXPECT_EQ(take_at(30, 60, 100).fps, 30.0);
}

TEST(LlfRepairs, TimecodeWrapsAtTheSecondMinuteHourAndMidnight) {
  const LlfTake take = read("wrap_second.csv");
  EXPECT_TRUE(take.repairs.empty());
  ASSERT_EQ(take.weights.size(0), 7);
  EXPECT_DOUBLE_EQ(take.fps, 30.0);
  for (size_t t = 1; t < 7; ++t) EXPECT_NEAR(take.times[t] - take.times[t - 1], 1.0 / 30, 1e-9);
  EXPECT_TRUE(torch::equal(take.weights, read("wrap_second.csv", strict()).weights));
  // Midnight: 23:59:59:58 -> 00:00:00:00 is one sample later, not a day earlier.
  const std::string midnight =
      "Timecode,BlendShapeCount,JawOpen\n23:59:59:56.000,1,0.1\n23:59:59:58.000,1,0.2\n00:00:00:00.000,1,0."
      "3\n"
      "00:00:00:02.000,1,0.4\n";
  const LlfTake m = parse_llf_csv(midnight, "m.csv");
  EXPECT_TRUE(m.repairs.empty());
  ASSERT_EQ(m.weights.size(0), 4);
  EXPECT_NEAR(m.times[2] - m.times[1], 1.0 / 30, 1e-9);
  // Backwards is an error in both modes.
  const std::string back =
      "Timecode,BlendShapeCount,JawOpen\n00:00:01:10.000,1,0.1\n00:00:01:12.000,1,0.2\n"
      "00:00:01:08.000,1,0.3\n";
  PN_EXPECT_THROW_WITH(parse_llf_csv(back, "b.csv"), FormatError,
                       "b.csv:4: column 'Timecode': timecode '00:00:01:08.000' goes backwards (previous row "
                       "'00:00:01:12.000')");
  PN_EXPECT_THROW_WITH(parse_llf_csv(back, "b.csv", strict()), FormatError, "goes backwards");
}

TEST(LlfRepairs, EdgesRotationsAndOptions) {
  // Leading and trailing tracking loss are held from the nearest tracked row.
  const std::string edges =
      "Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,0\n00:00:00:02.000,1,0.5\n"
      "00:00:00:04.000,1,0.6\n00:00:00:06.000,0\n";
  const LlfTake e = parse_llf_csv(edges, "e.csv");
  ASSERT_EQ(e.weights.size(0), 4);
  EXPECT_EQ(e.repairs.tracking_loss_rows, 2);
  ASSERT_EQ(e.repairs.gaps.size(), 2u);
  EXPECT_EQ(e.repairs.gaps[0].action, "held");
  EXPECT_EQ(e.repairs.gaps[1].line, 0);
  EXPECT_FLOAT_EQ(e.weights[0][arkit_index("jawOpen")].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(e.weights[3][arkit_index("jawOpen")].item<float>(), 0.6f);
  PN_EXPECT_THROW_WITH(parse_llf_csv("Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,0\n", "l.csv"),
                       FormatError, "l.csv:2: no tracked rows");
  // Tracking loss written as a full row with BlendShapeCount 0 and empty or zero cells.
  const LlfTake full = parse_llf_csv(
      "Timecode,BlendShapeCount,JawOpen,MouthClose\n00:00:00:00.000,2,0.1,0.2\n00:00:00:02.000,0,,\n"
      "00:00:00:04.000,0,0,0\n00:00:00:06.000,2,0.4,0.2\n",
      "f.csv");
  EXPECT_EQ(full.repairs.tracking_loss_rows, 2);
  EXPECT_EQ(full.repairs.filled_frames, 2);
  EXPECT_NEAR(full.weights[2][arkit_index("jawOpen")].item<float>(), 0.3f, 1e-6);
  PN_EXPECT_THROW_WITH(parse_llf_csv("Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,0,0.5\n", "z.csv"),
                       FormatError, "z.csv:2: column 'BlendShapeCount': BlendShapeCount should equal");
  // A 2-cell row that is not tracking loss (BlendShapeCount != 0) is still malformed.
  PN_EXPECT_THROW_WITH(parse_llf_csv("Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1\n", "c.csv"),
                       FormatError, "c.csv:2: wrong number of cells: 2 cells, header has 3");
  // Rotations are signed but must be angles.
  std::string rot = test::read_file(test::test_data("llf/tracking_loss.csv"));
  rot.replace(rot.find("0.1700"), 6, "4.0000");
  PN_EXPECT_THROW_WITH(parse_llf_csv(rot, "r.csv"), FormatError,
                       "r.csv:2: column 'LeftEyeYaw': rotation outside [-pi, pi] radians, got '4.0000'");
  // Swapping Jaw/Mouth L/R also swaps their clamp counts.
  const std::string lr = "Timecode,BlendShapeCount,JawLeft,JawRight\n00:00:00:00.000,2,1.05,0.5\n";
  LlfReadOptions swap;
  swap.swap_jaw_mouth_lr = true;
  EXPECT_EQ(parse_llf_csv(lr, "lr.csv").repairs.clamped[static_cast<size_t>(arkit_index("jawLeft"))], 1);
  EXPECT_EQ(parse_llf_csv(lr, "lr.csv", swap).repairs.clamped[static_cast<size_t>(arkit_index("jawRight"))],
            1);
}

}  // namespace phonemenet
