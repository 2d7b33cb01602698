// Checked size arithmetic (core/checked.h): sums and products that would wrap, negative sizes, narrowing.
#include <gtest/gtest.h>

#include <cstdint>
#include <limits>

#include "phonemenet/core/checked.h"
#include "phonemenet/core/errors.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

constexpr int64_t kMax64 = std::numeric_limits<int64_t>::max();

TEST(Checked, AddRefusesOverflowAndNegativeSizes) {
  int64_t s = -7;
  EXPECT_TRUE(checked_add(int64_t{2}, int64_t{3}, &s));
  EXPECT_EQ(s, 5);
  EXPECT_TRUE(checked_add(kMax64 - 8, int64_t{8}, &s));
  EXPECT_EQ(s, kMax64);
  s = -7;
  EXPECT_FALSE(checked_add(kMax64 - 3, int64_t{8}, &s));  // byteOffset + byteLength past INT64_MAX
  EXPECT_EQ(s, -7) << "untouched on failure";
  EXPECT_FALSE(checked_add(int64_t{-1}, int64_t{5}, &s));
  EXPECT_FALSE(checked_add(int64_t{5}, int64_t{-1}, &s));
  uint64_t u = 0;
  EXPECT_FALSE(checked_add(std::numeric_limits<uint64_t>::max(), uint64_t{1}, &u));
  size_t z = 0;
  EXPECT_FALSE(checked_add(std::numeric_limits<size_t>::max() - 7, size_t{8}, &z));  // at + 8 + len
  EXPECT_TRUE(checked_add(size_t{12}, size_t{8}, &z));
  EXPECT_EQ(z, 20u);
}

TEST(Checked, MulRefusesWrapsThatLookSmall) {
  uint64_t u = 1;
  EXPECT_FALSE(checked_mul(uint64_t{1} << 62, uint64_t{4}, &u));  // plain arithmetic gives 0
  EXPECT_EQ((uint64_t{1} << 62) * 4, 0u);
  int64_t s = 1;
  EXPECT_FALSE(checked_mul(int64_t{1} << 62, int64_t{4}, &s));
  EXPECT_FALSE(checked_mul(int64_t{3}, int64_t{-4}, &s));
  EXPECT_TRUE(checked_mul(int64_t{0}, kMax64, &s));
  EXPECT_EQ(s, 0);
  EXPECT_TRUE(checked_mul(int64_t{1} << 31, int64_t{1} << 31, &s));
  EXPECT_EQ(s, int64_t{1} << 62);
  size_t z = 0;
  EXPECT_FALSE(checked_mul(size_t{1} << 32, size_t{1} << 32, &z));
}

TEST(Checked, ThrowingFormsNameTheFileTheFieldAndTheValues) {
  EXPECT_EQ(checked_mul(int64_t{3}, int64_t{4}, "a.glb", "accessors[3].count * 4"), 12);
  PN_EXPECT_THROW_WITH(
      checked_mul(int64_t{1} << 62, int64_t{4}, "a.glb", "accessors[3].count * 4"), FormatError,
      "a.glb: accessors[3].count * 4: 4611686018427387904 * 4 does not fit in a signed 64-bit size");
  PN_EXPECT_THROW_WITH(checked_add(kMax64, int64_t{1}, "a.glb", "bufferViews[0]"), FormatError,
                       "a.glb: bufferViews[0]: 9223372036854775807 + 1 does not fit");
  PN_EXPECT_THROW_WITH(checked_add(int64_t{-4}, int64_t{1}, "x.npy", "shape"), FormatError,
                       "x.npy: shape: -4 + 1: a size cannot be negative");
  PN_EXPECT_THROW_WITH(checked_mul(uint64_t{1} << 63, uint64_t{2}, "f", ""), FormatError,
                       "f: 9223372036854775808 * 2 does not fit in an unsigned 64-bit size");
}

TEST(Checked, CastRefusesNegativeAndTooLargeValues) {
  int64_t s = 0;
  EXPECT_FALSE(checked_cast(uint64_t{1} << 63, &s));
  EXPECT_TRUE(checked_cast(uint64_t{1} << 62, &s));
  EXPECT_EQ(s, int64_t{1} << 62);
  size_t z = 0;
  EXPECT_FALSE(checked_cast(int64_t{-1}, &z));
  int32_t i = 0;
  EXPECT_FALSE(checked_cast(int64_t{1} << 31, &i));
  EXPECT_TRUE(checked_cast(int64_t{(1LL << 31) - 1}, &i));
  EXPECT_EQ(i, 2147483647);
  EXPECT_EQ(checked_cast<size_t>(int64_t{5}, "f", "count"), 5u);
  PN_EXPECT_THROW_WITH(checked_cast<size_t>(int64_t{-2}, "f", "count"), FormatError,
                       "f: count: -2: a size cannot be negative");
  PN_EXPECT_THROW_WITH(checked_cast<int32_t>(uint64_t{1} << 40, "f", "n"), FormatError,
                       "does not fit in a signed 32-bit size");
}

}  // namespace
}  // namespace phonemenet
