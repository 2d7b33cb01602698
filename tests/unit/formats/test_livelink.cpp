// Live Link Face UDP packets (formats/livelink.h): the byte layout, round trips, captures, bad packets.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/livelink.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

std::string be32(uint32_t v) {
  return {static_cast<char>(v >> 24), static_cast<char>((v >> 16) & 0xff), static_cast<char>((v >> 8) & 0xff),
          static_cast<char>(v & 0xff)};
}
std::string bef(float f) {
  uint32_t v = 0;
  std::memcpy(&v, &f, 4);
  return be32(v);
}

LiveLinkPacket sample() {
  LiveLinkPacket p;
  p.device_id = "dev";
  p.subject = "S01";
  p.frame = 1234;
  p.subframe = 0.25f;
  p.rate_numerator = 60;
  p.rate_denominator = 1;
  p.values[static_cast<size_t>(arkit_index("jawOpen"))] = 0.75f;
  p.values[static_cast<size_t>(arkit_index("mouthClose"))] = 0.125f;
  p.values[52] = 0.1f;  // head yaw
  return p;
}

// The bytes by hand: version 6, the two strings with big-endian lengths, the frame time, 61 values.
TEST(LiveLink, BytesAreTheAppsLayout) {
  const LiveLinkPacket p = sample();
  std::string want;
  want.push_back(6);
  want += be32(3) + "dev" + be32(3) + "S01";
  want += be32(1234) + bef(0.25f) + be32(60) + be32(1);
  want.push_back(61);
  for (int i = 0; i < 61; ++i) want += bef(p.values[static_cast<size_t>(i)]);
  const std::string got = encode_livelink_packet(p);
  EXPECT_EQ(got.size(), 1u + 4 + 3 + 4 + 3 + 16 + 1 + 61 * 4);
  EXPECT_EQ(got, want);
  EXPECT_EQ(arkit_index("jawOpen"), 17);  // Unreal's EARFaceBlendShape::JawOpen
  EXPECT_EQ(got.substr(1 + 4 + 3 + 4 + 3 + 16 + 1 + 17 * 4, 4), bef(0.75f));
  const LiveLinkPacket back = parse_livelink_packet(got, "p");
  EXPECT_EQ(back.device_id, "dev");
  EXPECT_EQ(back.subject, "S01");
  EXPECT_EQ(back.frame, 1234);
  EXPECT_FLOAT_EQ(back.subframe, 0.25f);
  EXPECT_EQ(back.values, p.values);
  EXPECT_NEAR(back.seconds(), 1234.25 / 60, 1e-9);
}

TEST(LiveLink, CapturesOfBackToBackDatagramsSplitByTheirStrings) {
  LiveLinkPacket a = sample(), b = sample();
  b.subject = "a longer subject name";
  b.frame = 1235;
  const auto packets = parse_livelink_capture(encode_livelink_packet(a) + encode_livelink_packet(b), "cap");
  ASSERT_EQ(packets.size(), 2u);
  EXPECT_EQ(packets[1].subject, "a longer subject name");
  EXPECT_EQ(packets[1].frame, 1235);
  PN_EXPECT_THROW_WITH(parse_livelink_capture(encode_livelink_packet(a) + "\x06", "cap"), FormatError,
                       "truncated Live Link packet");
}

TEST(LiveLink, BadPacketsNameTheOffsetAndTheValue) {
  const std::string good = encode_livelink_packet(sample());
  PN_EXPECT_THROW_WITH(parse_livelink_packet(good.substr(0, 40), "p"), FormatError,
                       "truncated Live Link packet");
  std::string v5 = good;
  v5[0] = 5;
  PN_EXPECT_THROW_WITH(parse_livelink_packet(v5, "p"), FormatError, "version 5, expected 6");
  std::string count = good;
  count[1 + 4 + 3 + 4 + 3 + 16] = 60;
  PN_EXPECT_THROW_WITH(parse_livelink_packet(count, "p"), FormatError, "60 values, expected 61");
  PN_EXPECT_THROW_WITH(parse_livelink_packet(good + "x", "p"), FormatError, "1 byte(s) after the values");
  std::string len = good;
  len.replace(1, 4, be32(1000));
  PN_EXPECT_THROW_WITH(parse_livelink_packet(len, "p"), FormatError, "device id claims 1000 bytes");
  std::string nan = good;
  nan.replace(1 + 4 + 3 + 4 + 3 + 16 + 1 + 17 * 4, 4, bef(std::nanf("")));
  PN_EXPECT_THROW_WITH(parse_livelink_packet(nan, "p"), FormatError, "value 17 (jawOpen) is not finite");
  LiveLinkPacket bad = sample();
  bad.values[3] = INFINITY;
  PN_EXPECT_THROW_WITH(encode_livelink_packet(bad), DataError, "value 3 (eyeLookOutLeft) is not finite");
  bad = sample();
  bad.rate_numerator = 0;
  PN_EXPECT_THROW_WITH(encode_livelink_packet(bad), DataError, "frame rate 0/1 is not positive");
}

}  // namespace
}  // namespace phonemenet
