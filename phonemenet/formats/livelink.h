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
/// The largest datagram Unreal's Live Link Face source accepts (its receive buffer): longer packets are
/// dropped there without a word. A packet is 270 bytes + the device id + the subject name, so the two
/// names may hold 504 bytes together.
constexpr size_t kLiveLinkMaxPacketBytes = 774;
/// The bytes of a packet whose names are `device_id` and `subject` (270 + both lengths).
size_t livelink_packet_bytes(const std::string& device_id, const std::string& subject);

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

/// Throws DataError when a packet with these names cannot reach Unreal: longer than
/// kLiveLinkMaxPacketBytes (naming the subject, its byte length and the maximum), or a name that is
/// not valid UTF-8. `stream` calls it once before the first frame.
void check_livelink_names(const std::string& device_id, const std::string& subject);

/// One datagram. Throws DataError for names check_livelink_names refuses, a non-positive rate or
/// non-finite values.
std::string encode_livelink_packet(const LiveLinkPacket& packet);

/// Decodes one datagram. Throws FormatError naming `name` and the byte offset for: a truncated packet,
/// a version other than 6, a string length beyond the packet, a count other than 61, trailing bytes, a
/// non-positive rate, or a non-finite value (naming its index and, for the weights, the shape).
/// With `consumed`, the packet starting at byte `start` is decoded, trailing bytes are allowed and
/// its length is stored there.
LiveLinkPacket parse_livelink_packet(const std::string& bytes, const std::string& name, size_t start = 0,
                                     size_t* consumed = nullptr);

/// "" when the packet's device id and subject name are valid UTF-8 (as Unreal reads them), else what is
/// wrong, e.g. "the device id 'ab\xff' is not UTF-8" (invalid bytes written as \xNN). The parser
/// keeps the bytes as they came; `listen` counts such a packet as bad.
std::string livelink_text_problem(const LiveLinkPacket& packet);

/// `s` with every byte that is not part of a valid UTF-8 sequence written as \xNN (so the result is
/// valid UTF-8 and can go into JSON).
std::string escape_invalid_utf8(const std::string& s);

/// The packets of a raw capture (datagrams written back to back, as `nc -ul 11111 > file` saves them;
/// each packet's length follows from its strings). FormatError naming `name` and the offset.
std::vector<LiveLinkPacket> parse_livelink_capture(const std::string& bytes, const std::string& name);

}  // namespace phonemenet
