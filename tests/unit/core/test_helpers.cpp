// The shared helpers every room uses: core/strings.h, core/rng.h, core/timing.h.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <numeric>
#include <set>
#include <stdexcept>
#include <string>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/enum_names.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/core/timing.h"
#include "tests/support.h"

namespace phonemenet {
namespace helpers_test {

// A full disk says so (ENOSPC from /dev/full), with the path and the size, instead of "write failed".
TEST(Bytes, WriteFailureNamesTheReason) {
  if (!std::filesystem::exists("/dev/full")) GTEST_SKIP() << "no /dev/full";
  PN_EXPECT_THROW_WITH(write_file_bytes("/dev/full", std::string(1 << 20, 'x')), DataError,
                       "/dev/full: writing 1048576 bytes failed: No space left on device");
  // The pointer form of FNV-1a is the string form.
  const std::string s = "phonemenet";
  EXPECT_EQ(fnv1a_64(s.data(), s.size()), fnv1a_64(s));
  EXPECT_EQ(fnv1a_64(s.data() + 5, 5, fnv1a_64(s.substr(0, 5))), fnv1a_64(s));
}

// PHONEMENET_REQUIRE_DEPENDENCIES (on in .ci/run) turns a skip for a dependency scripts/setup.sh
// installs into a failure: 1 requires, unset / empty / 0 do not, anything else is refused by name.
TEST(Support, RequireDependenciesSwitch) {
  const char* was = std::getenv("PHONEMENET_REQUIRE_DEPENDENCIES");
  const std::string saved = was != nullptr ? was : "";
  ::unsetenv("PHONEMENET_REQUIRE_DEPENDENCIES");
  EXPECT_FALSE(test::dependencies_required());
  ::setenv("PHONEMENET_REQUIRE_DEPENDENCIES", "0", 1);
  EXPECT_FALSE(test::dependencies_required());
  ::setenv("PHONEMENET_REQUIRE_DEPENDENCIES", "1", 1);
  EXPECT_TRUE(test::dependencies_required());
  ::setenv("PHONEMENET_REQUIRE_DEPENDENCIES", "yes", 1);
  PN_EXPECT_THROW_WITH(test::dependencies_required(), std::invalid_argument, "got 'yes'");
  if (was != nullptr)
    ::setenv("PHONEMENET_REQUIRE_DEPENDENCIES", saved.c_str(), 1);
  else
    ::unsetenv("PHONEMENET_REQUIRE_DEPENDENCIES");
}

TEST(Strings, ShellQuoteLeavesPlainWordsAndQuotesTheRest) {
  EXPECT_EQ(shell_quote("runs/demo_ict/vqvae"), "runs/demo_ict/vqvae");
  EXPECT_EQ(shell_quote("data.root=my corpus"), "'data.root=my corpus'");
  EXPECT_EQ(shell_quote("it's"), "'it'\\''s'");
  EXPECT_EQ(shell_quote(""), "''");
  EXPECT_EQ(hex64(0x1234ULL), "0000000000001234");
}

TEST(Strings, TrimOnlyAsciiWhitespace) {
  EXPECT_EQ(trim("  a b \t\r\n"), "a b");
  EXPECT_EQ(trim("\v\f x"), "x");
  EXPECT_EQ(trim(""), "");
  EXPECT_EQ(trim(" \t "), "");
  // UTF-8 bytes (here U+00A0 NO-BREAK SPACE) are not ASCII whitespace and stay.
  EXPECT_EQ(trim("\xC2\xA0x "), "\xC2\xA0x");
}

TEST(Strings, CaseMappingIsAsciiOnly) {
  EXPECT_EQ(to_lower("JawOpen_L"), "jawopen_l");
  EXPECT_EQ(to_upper("ah0"), "AH0");
  EXPECT_EQ(to_lower("\xC3\x89"), "\xC3\x89");  // "É" unchanged, bytes intact
}

TEST(Strings, SplitKeepsEmptyPiecesAndLinesDropTerminators) {
  EXPECT_EQ(split("a,,b", ','), (std::vector<std::string>{"a", "", "b"}));
  EXPECT_EQ(split("", ','), (std::vector<std::string>{""}));
  EXPECT_EQ(split(",", ','), (std::vector<std::string>{"", ""}));
  EXPECT_EQ(split_whitespace("  a \t b\n"), (std::vector<std::string>{"a", "b"}));
  EXPECT_EQ(split_lines("a\r\nb\n\nc"), (std::vector<std::string>{"a", "b", "", "c"}));
  EXPECT_EQ(split_lines("a\n"), (std::vector<std::string>{"a"}));
  EXPECT_TRUE(split_lines("").empty());
  EXPECT_EQ(join({"a", "b", "c"}, ", "), "a, b, c");
  EXPECT_TRUE(starts_with("mouthClose", "mouth"));
  EXPECT_FALSE(starts_with("m", "mouth"));
  EXPECT_TRUE(ends_with("eyeBlinkLeft", "Left"));
  EXPECT_FALSE(ends_with("Left", "eyeBlinkLeft"));
}

enum class Colour { kRed, kGreen, kBlue, kUnnamed };
constexpr NamedValue<Colour> kColours[] = {
    {Colour::kRed, "red"}, {Colour::kGreen, "green"}, {Colour::kBlue, "blue"}};
constexpr NamedValue<Colour> kOneColour[] = {{Colour::kRed, "red"}};

// One table gives the name, the parse and the choices of an error message; a value left out of the
// table is a programming error, not a default.
TEST(EnumNames, OneTableNamesParsesAndListsChoices) {
  EXPECT_EQ(enum_name(kColours, Colour::kGreen), "green");
  EXPECT_EQ(find_enum(kColours, "blue"), Colour::kBlue);
  EXPECT_EQ(find_enum(kColours, "Blue"), std::nullopt);  // exact
  EXPECT_EQ(find_enum(kColours, ""), std::nullopt);
  EXPECT_EQ(enum_choices(kColours), "red, green or blue");
  EXPECT_EQ(enum_choices(kOneColour), "red");
  PN_EXPECT_THROW_WITH(enum_name(kColours, Colour::kUnnamed), std::logic_error, "enum value 3 has no name");
}

TEST(Rng, SplitMix64ReferenceValues) {
  // SplitMix64 from seed 0: the published first outputs of the reference generator.
  SplitMix64 r(0);
  EXPECT_EQ(r.next(), 0xE220A8397B1DCDAFULL);
  EXPECT_EQ(r.next(), 0x6E789E6AA1B965F4ULL);
  EXPECT_EQ(r.next(), 0x06C45D188009454FULL);
  EXPECT_EQ(splitmix64(0), 0xE220A8397B1DCDAFULL);
}

TEST(Rng, StateRoundTripsAndDrawsAreInRange) {
  SplitMix64 a(42);
  for (int i = 0; i < 5; ++i) a.next();
  SplitMix64 b(0);
  b.set_state(a.state());
  EXPECT_EQ(a.next(), b.next());
  std::set<uint64_t> seen;
  double sum = 0, sq = 0;
  const int n = 20000;
  for (int i = 0; i < n; ++i) {
    const double u = a.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    const uint64_t k = a.below(7);
    ASSERT_LT(k, 7u);
    seen.insert(k);
    const double z = a.normal();
    sum += z;
    sq += z * z;
  }
  EXPECT_EQ(seen.size(), 7u);
  EXPECT_NEAR(sum / n, 0.0, 0.05);
  EXPECT_NEAR(sq / n, 1.0, 0.05);
}

TEST(Rng, DerivedSeedsAreDistinctAndStable) {
  const uint64_t a = derive_seed(7, {1, 2});
  EXPECT_EQ(a, derive_seed(7, {1, 2}));
  EXPECT_NE(a, derive_seed(7, {2, 1}));
  EXPECT_NE(a, derive_seed(8, {1, 2}));
  EXPECT_NE(derive_seed(7, {}), derive_seed(7, {0}));
}

TEST(Timing, CumulativeRoundingNeverDrifts) {
  // 10 phones of 0.05 s at 30 fps: 1.5 frames each; rounding each would give 20 (or 10) frames,
  // rounding boundaries gives round(15) = 15.
  const std::vector<int64_t> f = round_cumulative(std::vector<double>(10, 0.05), 30);
  EXPECT_EQ(std::accumulate(f.begin(), f.end(), int64_t{0}), 15);
  for (int64_t v : f) EXPECT_TRUE(v == 1 || v == 2) << v;
  EXPECT_EQ(round_cumulative({0.0, 0.01, 0.1}, 30), (std::vector<int64_t>{0, 0, 3}));
  EXPECT_TRUE(round_cumulative({}, 30).empty());
  PN_EXPECT_THROW_WITH(round_cumulative({0.1, -0.2}, 30, "phones"), DataError, "phones: duration 1 is");
  PN_EXPECT_THROW_WITH(round_cumulative({NAN}, 30), DataError, "duration 0");
}

}  // namespace helpers_test
}  // namespace phonemenet
