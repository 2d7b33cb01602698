// Lip-sync metrics (evaluation/lipsync.h): hand-built mouths with known answers and the rigs'
// lip-sync sets. The evaluator's lip-sync table against the NumPy oracle is in test_evaluator.cpp.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "datasets/rig.h"
#include "evaluation/lipsync.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "tests/support.h"

namespace phonemenet {
namespace test_lipsync_detail {

// A four-vertex mouth (front view, y up, cm):
//
//            u (0, 0)          u: upper inner lip   (vertex 0)
//   r (-2,0) ---+--- (2,0) l   l / r: mouth corners (vertices 2 / 3; l is +x, the head's left)
//            d (0, 0)          d: lower inner lip   (vertex 1), on u in the template (lips closed)
//
// The lower lip drops by `open[t]` cm at frame t; the corners move in by `narrow[t]` cm each.
torch::Tensor mouth_template() {
  return torch::tensor({0.0F, 0.0F, 0.0F, 0.0F, 0.0F, 0.0F, 2.0F, 0.0F, 0.0F, -2.0F, 0.0F, 0.0F})
      .view({4, 3});
}
LipSyncRegions mouth_regions() {
  LipSyncRegions r;
  r.upper = {0};
  r.lower = {1};
  r.corner_left = {2};
  r.corner_right = {3};
  r.axis = 1;
  r.up = 1;
  return r;
}
torch::Tensor mouth_deltas(const std::vector<double>& open, const std::vector<double>& narrow = {}) {
  const auto T = static_cast<int64_t>(open.size());
  torch::Tensor d = torch::zeros({T, 12});
  for (int64_t t = 0; t < T; ++t) {
    d[t][1 * 3 + 1] = -open[static_cast<size_t>(t)];
    if (!narrow.empty()) {
      d[t][2 * 3 + 0] = -narrow[static_cast<size_t>(t)];
      d[t][3 * 3 + 0] = narrow[static_cast<size_t>(t)];
    }
  }
  return d;
}

TEST(LipSync, CurvesOfTheHandBuiltMouth) {
  const torch::Tensor d = mouth_deltas({0.0, 1.0, 0.5}, {0.0, 0.0, 0.25});
  const std::vector<double> gap = lip_gap_curve(d, mouth_template(), mouth_regions());
  ASSERT_EQ(gap.size(), 3U);
  EXPECT_DOUBLE_EQ(gap[0], 0.0);
  EXPECT_DOUBLE_EQ(gap[1], 1.0);
  EXPECT_DOUBLE_EQ(gap[2], 0.5);
  const std::vector<double> w = mouth_width_curve(d, mouth_template(), mouth_regions());
  EXPECT_DOUBLE_EQ(w[0], 4.0);
  EXPECT_DOUBLE_EQ(w[2], 3.5);
  // An upside-down rig (up = -1 along y) gives the same gap.
  LipSyncRegions flipped = mouth_regions();
  flipped.up = -1;
  torch::Tensor tpl = mouth_template();
  tpl.select(1, 1).mul_(-1);
  torch::Tensor fd = d.clone().view({3, 4, 3});
  fd.select(2, 1).mul_(-1);
  EXPECT_DOUBLE_EQ(lip_gap_curve(fd.view({3, 12}), tpl, flipped)[1], 1.0);
  PN_EXPECT_THROW_WITH(lip_gap_curve(torch::zeros({3, 11}), mouth_template(), mouth_regions()), c10::Error,
                       "deltas must be [T, V*3]");
  LipSyncRegions bad = mouth_regions();
  bad.lower = {7};
  PN_EXPECT_THROW_WITH(lip_gap_curve(d, mouth_template(), bad), c10::Error, "lower inner-lip vertex 7");
}

TEST(LipSync, PhoneClassesAndSpans) {
  EXPECT_TRUE(is_bilabial("M"));
  EXPECT_TRUE(is_bilabial("B"));
  EXPECT_FALSE(is_bilabial("F"));
  EXPECT_TRUE(is_rounded("UW1"));
  EXPECT_TRUE(is_rounded("W"));
  EXPECT_TRUE(is_open_vowel("AA0"));
  EXPECT_FALSE(is_open_vowel("IY1"));
  const auto s = phone_spans({"sil", "B", "AA1", "B", "IY0"}, {2, 3, 4, 0, 2}, is_bilabial);
  ASSERT_EQ(s.size(), 1U);  // the zero-length B has no frame
  EXPECT_EQ(s[0].begin, 2);
  EXPECT_EQ(s[0].end, 5);
  PN_EXPECT_THROW_WITH(phone_spans({"B"}, {1, 2}, is_bilabial), c10::Error, "1 phones but 2 durations");
}

// "AA" open by 1 cm for 5 frames, "M" closed for 3 (frames 5-7), "AA" open again: the GT closes, a
// prediction that only half-closes does not, and its gap error is that half.
TEST(LipSync, BilabialClosureOfKnownFrames) {
  std::vector<double> gt(16, 1.0), half(16, 1.0);
  for (int t = 5; t < 8; ++t) gt[static_cast<size_t>(t)] = 0.0, half[static_cast<size_t>(t)] = 0.5;
  const std::vector<std::string> phones = {"AA1", "M", "AA1"};
  const std::vector<int64_t> durations = {5, 3, 8};
  const auto bil = phone_spans(phones, durations, is_bilabial);
  const auto open = phone_spans(phones, durations, is_open_vowel);
  const torch::Tensor tpl = mouth_template();
  const LipSyncRegions r = mouth_regions();
  auto curve = [&](const std::vector<double>& g) { return lip_gap_curve(mouth_deltas(g), tpl, r); };
  const std::vector<double> w(16, 4.0);
  const LipSyncOptions o;
  const SequenceLipSync self = sequence_lipsync("s", curve(gt), curve(gt), w, w, 0, 4, bil, {}, open, o);
  const SequenceLipSync pred = sequence_lipsync("s", curve(gt), curve(half), w, w, 0, 4, bil, {}, open, o);
  ASSERT_EQ(self.min_gap.size(), 1U);
  EXPECT_DOUBLE_EQ(self.min_gap[0], 0.0);
  EXPECT_DOUBLE_EQ(pred.min_gap[0], 0.5);
  EXPECT_EQ(self.open_gap_gt.size(), 13U);  // the open-vowel frames
  // τ = 0 + 0.25 · (median open gap 1.0 − 0) = 0.25.
  const double tau = closure_threshold({self}, 0.25);
  EXPECT_DOUBLE_EQ(tau, 0.25);
  const LipSyncMetrics ms = reduce_lipsync({self}, tau), mp = reduce_lipsync({pred}, tau);
  EXPECT_DOUBLE_EQ(ms.closure_rate, 1.0);
  EXPECT_DOUBLE_EQ(ms.gap_mae, 0.0);
  EXPECT_DOUBLE_EQ(ms.correlation, 1.0);
  EXPECT_DOUBLE_EQ(ms.lag_median_ms, 0.0);
  EXPECT_DOUBLE_EQ(mp.closure_rate, 0.0);
  EXPECT_DOUBLE_EQ(mp.gap_mae, 0.5);
  // Pass-through: π = GT's lowest gap 0 − (τ 0.25 − closure 0) = −0.25. Lips pressed 0.5 cm through
  // each other on 2 of the 16 frames count; GT itself scores 0.
  const double floor = pass_through_floor({self}, tau);
  EXPECT_DOUBLE_EQ(floor, -0.25);
  std::vector<double> pressed = gt;
  pressed[6] = -0.5;
  pressed[7] = -0.5;
  const SequenceLipSync sp = sequence_lipsync("s", curve(gt), curve(pressed), w, w, 0, 4, bil, {}, open, o);
  EXPECT_DOUBLE_EQ(reduce_lipsync({sp}, tau, floor).pass_through, 2.0 / 16.0);
  EXPECT_DOUBLE_EQ(reduce_lipsync({self}, tau, floor).pass_through, 0.0);
  EXPECT_DOUBLE_EQ(reduce_lipsync({sp}, tau, floor).closure_rate, 1.0);  // closed, as far as Closure sees
  // The ±1-frame padding: a closure one frame late still counts; two frames late does not.
  std::vector<double> late1(16, 1.0), late2(16, 1.0);
  late1[8] = 0.0;
  late2[9] = 0.0;
  EXPECT_DOUBLE_EQ(sequence_lipsync("s", curve(gt), curve(late1), w, w, 0, 4, bil, {}, open, o).min_gap[0],
                   0.0);
  EXPECT_DOUBLE_EQ(sequence_lipsync("s", curve(gt), curve(late2), w, w, 0, 4, bil, {}, open, o).min_gap[0],
                   1.0);
  // Unmeasured GT frames (NaN) are left out: with the whole span unmeasured the bilabial is skipped.
  std::vector<double> g = curve(gt);
  for (int t = 4; t < 9; ++t) g[static_cast<size_t>(t)] = NAN;
  EXPECT_TRUE(sequence_lipsync("s", g, curve(gt), w, w, 0, 4, bil, {}, open, o).min_gap.empty());
}

// A curve shifted by 3 frames is 100 ms late at 30 fps; shifted the other way, 100 ms early.
TEST(LipSync, LagOfAShiftedCurve) {
  std::vector<double> a(60), late(60), early(60);
  auto f = [](int t) { return std::sin(0.37 * t) + 0.5 * std::sin(0.11 * t + 1.0); };
  for (int t = 0; t < 60; ++t) {
    a[static_cast<size_t>(t)] = f(t);
    late[static_cast<size_t>(t)] = f(t - 3);
    early[static_cast<size_t>(t)] = f(t + 3);
  }
  EXPECT_EQ(best_lag(a, late, 10), 3.0);
  EXPECT_EQ(best_lag(a, early, 10), -3.0);
  EXPECT_EQ(best_lag(a, a, 10), 0.0);
  const std::vector<double> w(60, 4.0);
  LipSyncOptions o;
  o.fps = 30;
  EXPECT_NEAR(sequence_lipsync("s", a, late, w, w, 0, 4, {}, {}, {}, o).lag_ms, 100.0, 1e-9);
  EXPECT_NEAR(sequence_lipsync("s", a, early, w, w, 0, 4, {}, {}, {}, o).lag_ms, -100.0, 1e-9);
  // A constant curve (the neutral face) has no correlation and no lag: N/A, not a number.
  const std::vector<double> flat(60, 0.0);
  EXPECT_TRUE(std::isnan(pearson(a, flat)));
  EXPECT_TRUE(std::isnan(best_lag(a, flat, 10)));
  const SequenceLipSync z = sequence_lipsync("s", a, flat, w, w, 0, 4, {}, {}, {}, o);
  const LipSyncMetrics m = reduce_lipsync({z}, 0.1);
  EXPECT_TRUE(std::isnan(m.correlation) && std::isnan(m.lag_median_ms));
  EXPECT_EQ(m.correlated, 0);
  // Pearson by hand: (1,2,3) against (2,4,7): r = 0.99339926.
  EXPECT_NEAR(pearson({1, 2, 3}, {2, 4, 7}), 0.9933992677987828, 1e-12);
  EXPECT_DOUBLE_EQ(percentile({4, 1, 3, 2}, 0.5), 2.5);
  EXPECT_DOUBLE_EQ(percentile({4, 1, 3, 2}, 0.25), 1.75);
}

// On UW the GT's corners move in by 0.5 cm each (width 4 -> 3); a method moving them in by 0.25
// reproduces half the narrowing, at 3.5 / 3 of GT's width.
TEST(LipSync, RoundingWidthAndNarrowing) {
  const std::vector<std::string> phones = {"AA1", "UW1", "AA1"};
  const std::vector<int64_t> durations = {4, 4, 4};
  std::vector<double> open(12, 1.0), n_gt(12, 0.0), n_half(12, 0.0);
  for (int t = 4; t < 8; ++t) n_gt[static_cast<size_t>(t)] = 0.5, n_half[static_cast<size_t>(t)] = 0.25;
  const torch::Tensor tpl = mouth_template();
  const LipSyncRegions r = mouth_regions();
  const auto round = phone_spans(phones, durations, is_rounded);
  const auto g = lip_gap_curve(mouth_deltas(open, n_gt), tpl, r);
  const auto wg = mouth_width_curve(mouth_deltas(open, n_gt), tpl, r);
  const auto wh = mouth_width_curve(mouth_deltas(open, n_half), tpl, r);
  const LipSyncOptions o;
  const LipSyncMetrics m =
      reduce_lipsync({sequence_lipsync("s", g, g, wg, wh, 0, 4, {}, round, {}, o)}, 0.25);
  EXPECT_EQ(m.rounding_frames, 4);
  EXPECT_NEAR(m.width_ratio, 3.5 / 3.0, 1e-12);
  EXPECT_NEAR(m.narrowing, 0.5, 1e-12);
  EXPECT_TRUE(std::isnan(m.closure_rate));  // no bilabial
}

// The built-in head and (when present) the ICT rig declare their lip-sync sets: closed in the
// template, open under jawOpen, narrower under mouthPucker.
void check_rig_mouth(const BlendshapeRig& rig) {
  for (const char* n : {"lip_inner_upper", "lip_inner_lower", "mouth_corner_left", "mouth_corner_right"})
    ASSERT_TRUE(rig.has_region(n)) << rig.name() << " " << n;
  LipSyncRegions r;
  const torch::Tensor mask = rig.mask().to(torch::kInt64);
  auto to_masked = [&](const char* name) {
    std::vector<int64_t> out;
    const torch::Tensor m = rig.masked_region(name).to(torch::kInt64).contiguous();
    out.assign(m.data_ptr<int64_t>(), m.data_ptr<int64_t>() + m.numel());
    return out;
  };
  r.upper = to_masked("lip_inner_upper");
  r.lower = to_masked("lip_inner_lower");
  r.corner_left = to_masked("mouth_corner_left");
  r.corner_right = to_masked("mouth_corner_right");
  ASSERT_TRUE(r.complete());
  const torch::Tensor tpl = rig.neutral().to(torch::kFloat).index_select(0, mask);
  auto shape = [&](const std::string& name) {
    torch::Tensor w = torch::zeros({1, 52});
    const auto& names = arkit_names();
    const auto it = std::find(names.begin(), names.end(), name);
    w[0][it - names.begin()] = 1.0;
    return rig.deltas(w);
  };
  const torch::Tensor still = torch::zeros({1, 3 * tpl.size(0)});
  const double g0 = lip_gap_curve(still, tpl, r)[0];
  const double g_open = lip_gap_curve(shape("jawOpen"), tpl, r)[0];
  EXPECT_LT(std::abs(g0), 0.2) << rig.name() << ": the template's lips are closed";
  EXPECT_GT(g_open - g0, 0.8) << rig.name() << ": jawOpen opens the lips by more than 8 mm";
  const double w0 = mouth_width_curve(still, tpl, r)[0];
  EXPECT_LT(mouth_width_curve(shape("mouthPucker"), tpl, r)[0], w0 - 0.2) << rig.name();
  EXPECT_GT(mouth_width_curve(shape("mouthSmileLeft") + shape("mouthSmileRight"), tpl, r)[0], w0)
      << rig.name();
}

TEST(LipSync, RigsDeclareTheirMouth) {
  check_rig_mouth(BlendshapeRig::load("procedural"));
  const std::string ict = test::ict_facekit_dir();
  if (ict.empty()) GTEST_SKIP() << "ICT-FaceKit not present";
  check_rig_mouth(BlendshapeRig::load(ict));
}

}  // namespace test_lipsync_detail
}  // namespace phonemenet
