#pragma once
/// Live Link Face UDP packets, as the iPhone app sends them to Unreal's Live Link (default port 11111).
///
///   LiveLinkPacket p;
///   p.subject = "PhonemeNet";
///   p.frame = 42;
///   p.values[arkit_index("jawOpen")] = 0.6f;
///   const std::string bytes = encode_livelink_packet(p);    // one datagram
///   const LiveLinkPacket back = parse_livelink_packet(bytes, "udp:11111#7");
///
/// Layout, every number big-endian:
///   u8 version (6) | u32 length + device id (UTF-8) | u32 length + subject name (UTF-8) |
///   i32 frame number | f32 sub-frame | i32 rate numerator | i32 rate denominator |
///   u8 count (61) | 61 × f32: the 52 ARKit weights in Apple's order (arkit_names(), Unreal's
///   EARFaceBlendShape 0..51), then head yaw, pitch, roll, left eye yaw, pitch, roll, right eye yaw,
///   pitch, roll (radians).
/// The frame time is the frame number plus the sub-frame at numerator / denominator frames per second.
#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace phonemenet {

constexpr uint8_t kLiveLinkVersion = 6;
constexpr int kLiveLinkValues = 61;  ///< 52 ARKit weights + 9 head/eye rotations

struct LiveLinkPacket {
  uint8_t version = kLiveLinkVersion;
  std::string device_id;  ///< the sender (the app sends a UUID-like string)
  std::string subject;    ///< the Live Link subject name Unreal lists
  int32_t frame = 0;      ///< frame number at the rate below
  float subframe = 0;     ///< fraction of a frame, [0, 1)
  int32_t rate_numerator = 30, rate_denominator = 1;
  std::array<float, kLiveLinkValues> values{};  ///< see the file comment

  /// Seconds of the frame time: (frame + subframe) · denominator / numerator.
  double seconds() const;
};

/// One datagram. Throws DataError for names longer than 64 KiB, a non-positive rate or non-finite values.
std::string encode_livelink_packet(const LiveLinkPacket& packet);

/// Decodes one datagram. Throws FormatError naming `name` and the byte offset for: a truncated packet,
/// a version other than 6, a string length beyond the packet, a count other than 61, trailing bytes, a
/// non-positive rate, or a non-finite value (naming its index and, for the weights, the shape).
/// With `consumed`, the packet starting at byte `start` is decoded, trailing bytes are allowed and
/// its length is stored there.
LiveLinkPacket parse_livelink_packet(const std::string& bytes, const std::string& name, size_t start = 0,
                                     size_t* consumed = nullptr);

/// The packets of a raw capture (datagrams written back to back, as `nc -ul 11111 > file` saves them;
/// each packet's length follows from its strings). FormatError naming `name` and the offset.
std::vector<LiveLinkPacket> parse_livelink_capture(const std::string& bytes, const std::string& name);

}  // namespace phonemenet
