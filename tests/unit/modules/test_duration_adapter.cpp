// DurationAdapter: the three modes, zero-length phones, batching, gradients, bad input.
#include <gtest/gtest.h>

#include "phonemenet/modules/duration_adapter.h"
#include "tests/support.h"

namespace phonemenet {
namespace duration_adapter_test {

torch::Tensor lengths_of(std::vector<int64_t> v) {
  return torch::tensor(v, torch::kLong);
}

// Adapter output for one-hot phone embeddings = the [T, S] weight matrix.
torch::Tensor weights_matrix(AdapterMode mode, const std::vector<int64_t>& d) {
  DurationAdapter adapter(DurationAdapterOptions().mode(mode));
  const auto s = static_cast<int64_t>(d.size());
  return adapter->forward_single(torch::eye(s), torch::tensor(d, torch::kLong));
}

void expect_rows(const torch::Tensor& got, const std::vector<std::vector<float>>& want) {
  ASSERT_EQ(got.size(0), static_cast<int64_t>(want.size())) << got;
  for (size_t t = 0; t < want.size(); ++t)
    for (size_t s = 0; s < want[t].size(); ++s)
      EXPECT_NEAR(got[t][s].item<float>(), want[t][s], 1e-6) << "frame " << t << " phone " << s << "\n"
                                                             << got;
}

// ---------------------------------------------------------------- duration adapter
// d = [2, 0, 3], phones a, b, c (b has no window):
//   frames  | 0 | 1 | 2 | 3 | 4 |
//   window  | a   a | c   c   c |
TEST(DurationAdapter, InterpolateStartKeyframesSkipsZeroLengthAndHoldsLast) {
  expect_rows(weights_matrix(AdapterMode::kInterpolate, {2, 0, 3}),
              {{1, 0, 0}, {0.5, 0, 0.5}, {0, 0, 1}, {0, 0, 1}, {0, 0, 1}});
  // d = [3, 1, 2]: α = 0, 1/3, 2/3 in a's window; b's single frame is b itself; c holds.
  expect_rows(weights_matrix(AdapterMode::kInterpolate, {3, 1, 2}),
              {{1, 0, 0}, {2.f / 3, 1.f / 3, 0}, {1.f / 3, 2.f / 3, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, 1}});
  // Leading and trailing zero-length phones: exactly as if deleted.
  expect_rows(weights_matrix(AdapterMode::kInterpolate, {0, 2, 2, 0}),
              {{0, 1, 0, 0}, {0, 0.5, 0.5, 0}, {0, 0, 1, 0}, {0, 0, 1, 0}});
}

TEST(DurationAdapter, InterpolateCenterKeyframesAtWindowCentres) {
  // centres: a at 0.5, c at 3 → t=0 holds a, t=1 α=0.2, t=2 α=0.6, t≥3 holds c.
  expect_rows(weights_matrix(AdapterMode::kInterpolateCenter, {2, 0, 3}),
              {{1, 0, 0}, {0.8f, 0, 0.2f}, {0.4f, 0, 0.6f}, {0, 0, 1}, {0, 0, 1}});
  // d = [0, 2, 2, 0]: centres 0.5, 2.5 → b, .75b+.25c, .25b+.75c, c.
  expect_rows(weights_matrix(AdapterMode::kInterpolateCenter, {0, 2, 2, 0}),
              {{0, 1, 0, 0}, {0, 0.75f, 0.25f, 0}, {0, 0.25f, 0.75f, 0}, {0, 0, 1, 0}});
}

TEST(DurationAdapter, RepeatIsTheLengthRegulator) {
  expect_rows(weights_matrix(AdapterMode::kRepeat, {2, 0, 3}),
              {{1, 0, 0}, {1, 0, 0}, {0, 0, 1}, {0, 0, 1}, {0, 0, 1}});
}

TEST(DurationAdapter, DegenerateSequences) {
  for (AdapterMode mode :
       {AdapterMode::kInterpolate, AdapterMode::kInterpolateCenter, AdapterMode::kRepeat}) {
    expect_rows(weights_matrix(mode, {4}), {{1}, {1}, {1}, {1}});
    EXPECT_EQ(weights_matrix(mode, {0, 0}).sizes(), (std::vector<int64_t>{0, 2}));
  }
}

TEST(DurationAdapter, GradientsReachTheEmbeddingsButNotSkippedPhones) {
  torch::Tensor h = torch::randn({3, 4}, torch::requires_grad());
  DurationAdapter adapter;
  adapter->forward_single(h, torch::tensor({2, 0, 3}, torch::kLong)).sum().backward();
  // column sums of the interpolate weights: a = 1 + 0.5, b = 0, c = 0.5 + 3
  EXPECT_TRUE(torch::allclose(h.grad().select(1, 0), torch::tensor({1.5f, 0.f, 3.5f})));
  EXPECT_TRUE(torch::allclose(h.grad(), h.grad().select(1, 0).unsqueeze(1).expand({3, 4})));
}

TEST(DurationAdapter, BatchedMatchesSingleAndPadsWithZeros) {
  torch::manual_seed(1);
  for (AdapterMode mode :
       {AdapterMode::kInterpolate, AdapterMode::kInterpolateCenter, AdapterMode::kRepeat}) {
    DurationAdapter adapter(DurationAdapterOptions().mode(mode));
    torch::Tensor h = torch::randn({2, 4, 3});
    torch::Tensor d = torch::tensor({3, 0, 2, 1, 1, 4, 0, 0}, torch::kLong).view({2, 4});
    AdaptedFrames out = adapter(h, lengths_of({4, 2}), d, lengths_of({6, 5}));
    ASSERT_EQ(out.frames.sizes(), (std::vector<int64_t>{2, 6, 3}));
    EXPECT_TRUE(torch::equal(out.frame_lengths, lengths_of({6, 5})));
    EXPECT_TRUE(torch::equal(out.mask[1], torch::tensor({1, 1, 1, 1, 1, 0}).to(torch::kBool)));
    EXPECT_TRUE(torch::allclose(out.frames[0], adapter->forward_single(h[0], d[0])));
    EXPECT_TRUE(
        torch::allclose(out.frames[1].slice(0, 0, 5), adapter->forward_single(h[1].slice(0, 0, 2), d[1].slice(0, 0, 2))));
    EXPECT_EQ(out.frames[1][5].abs().sum().item<float>(), 0.f);
  }
}

TEST(DurationAdapter, BadInputNamesTheValues) {
  DurationAdapter adapter;
  torch::Tensor h = torch::randn({3, 2});
  PN_EXPECT_THROW_WITH(adapter->forward_single(h, torch::tensor({1, -2, 3}, torch::kLong)), c10::Error,
                       "durations[1] = -2 is negative");
  PN_EXPECT_THROW_WITH(adapter->forward_single(h, torch::tensor({1, 2}, torch::kLong)), c10::Error,
                       "durations must be [S] = [3]");
  PN_EXPECT_THROW_WITH(adapter->forward_single(h, torch::tensor({1.f, 2.f, 3.f})), c10::Error, "must be an integral tensor");
  PN_EXPECT_THROW_WITH(adapter->forward_single_checked(h, torch::tensor({1, 2, 3}, torch::kLong), 7), c10::Error,
                       "durations sum to 6 frames but 7 frames were expected");
  torch::Tensor hb = torch::randn({2, 3, 2});
  torch::Tensor db = torch::tensor({1, 1, 1, 2, 2, 5}, torch::kLong).view({2, 3});
  PN_EXPECT_THROW_WITH(adapter(hb, lengths_of({3, 2}), db, torch::Tensor()), c10::Error,
                       "durations[1, 2] = 5 lies beyond phone_lengths[1] = 2 and must be 0");
  PN_EXPECT_THROW_WITH(adapter(hb, lengths_of({3, 3}), db, lengths_of({3, 8})), c10::Error,
                       "item 1: durations sum to 9 frames but total_frames[1] = 8");
  PN_EXPECT_THROW_WITH(adapter(hb, lengths_of({3, 4}), db, torch::Tensor()), c10::Error,
                       "phone_lengths[1] = 4 is outside 0..3");
}

}  // namespace duration_adapter_test
}  // namespace phonemenet
