// Live Link Face UDP packets (see livelink.h).
#include "phonemenet/formats/livelink.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>

#include "phonemenet/core/checked.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"

namespace phonemenet {

namespace livelink_detail {

void put_u32(std::string& out, uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<char>((v >> s) & 0xff));
}

void put_f32(std::string& out, float f) {
  uint32_t v = 0;
  std::memcpy(&v, &f, sizeof v);
  put_u32(out, v);
}

void put_string(std::string& out, const std::string& s) {  // check_livelink_names bounds the length
  put_u32(out, static_cast<uint32_t>(s.size()));
  out += s;
}

// Bytes of a packet besides its two names: version, two lengths, the frame time, count and values.
constexpr size_t kFixedBytes = 1 + 4 + 4 + 16 + 1 + 4 * kLiveLinkValues;
static_assert(kFixedBytes == 270, "the Live Link Face layout");

// Length of the valid UTF-8 sequence starting at s[i] (1..4), 0 when the bytes there are not one
// (stray continuation bytes, overlong forms, surrogates, code points past U+10FFFF, cut sequences).
size_t utf8_sequence(const std::string& s, size_t i) {
  const auto byte = [&](size_t k) { return static_cast<unsigned char>(s[k]); };
  const unsigned char c = byte(i);
  if (c < 0x80) return 1;
  size_t n = 0;
  uint32_t cp = 0, min = 0;
  if ((c & 0xE0) == 0xC0) {
    n = 2, cp = c & 0x1Fu, min = 0x80;
  } else if ((c & 0xF0) == 0xE0) {
    n = 3, cp = c & 0x0Fu, min = 0x800;
  } else if ((c & 0xF8) == 0xF0) {
    n = 4, cp = c & 0x07u, min = 0x10000;
  } else {
    return 0;
  }
  if (s.size() - i < n) return 0;
  for (size_t k = 1; k < n; ++k) {
    if ((byte(i + k) & 0xC0) != 0x80) return 0;
    cp = (cp << 6) | (byte(i + k) & 0x3Fu);
  }
  if (cp < min || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return 0;
  return n;
}

bool is_utf8(const std::string& s) {
  for (size_t i = 0; i < s.size();) {
    const size_t n = utf8_sequence(s, i);
    if (n == 0) return false;
    i += n;
  }
  return true;
}

const char* value_name(int i) {
  static const char* kRotations[] = {"headYaw",     "headPitch",     "headRoll",
                                     "leftEyeYaw",  "leftEyePitch",  "leftEyeRoll",
                                     "rightEyeYaw", "rightEyePitch", "rightEyeRoll"};
  return i < kArkitCount ? arkit_names()[static_cast<size_t>(i)].c_str() : kRotations[i - kArkitCount];
}

class Reader {
 public:
  Reader(const std::string& bytes, const std::string& name, size_t start)
      : b_(bytes), name_(name), at_(start) {}
  size_t offset() const { return at_; }
  void need(size_t n, const char* what) {
    if (at_ > b_.size() || b_.size() - at_ < n)
      throw FormatError::at_offset(name_, static_cast<int64_t>(at_),
                                   std::string("truncated Live Link packet: ") + what + " needs " +
                                       std::to_string(n) + " byte(s), " + std::to_string(b_.size() - at_) +
                                       " left");
  }
  uint8_t u8(const char* what) {
    need(1, what);
    return static_cast<uint8_t>(b_[at_++]);
  }
  uint32_t u32(const char* what) {
    need(4, what);
    uint32_t v = 0;
    for (int k = 0; k < 4; ++k) v = (v << 8) | static_cast<uint8_t>(b_[at_++]);
    return v;
  }
  float f32(const char* what) {
    const uint32_t v = u32(what);
    float f = 0;
    std::memcpy(&f, &v, sizeof f);
    return f;
  }
  std::string str(const char* what) {
    const size_t at = at_;
    const uint32_t n = u32(what);
    if (n > b_.size() - at_)
      throw FormatError::at_offset(name_, static_cast<int64_t>(at),
                                   std::string("Live Link packet: the ") + what + " claims " +
                                       std::to_string(n) + " bytes, " + std::to_string(b_.size() - at_) +
                                       " left");
    std::string s = b_.substr(at_, n);
    at_ += n;
    return s;
  }

 private:
  const std::string& b_;
  const std::string& name_;
  size_t at_ = 0;
};

}  // namespace livelink_detail

size_t livelink_packet_bytes(const std::string& device_id, const std::string& subject) {
  size_t n = 0;
  if (!checked_add(livelink_detail::kFixedBytes, device_id.size(), &n) || !checked_add(n, subject.size(), &n))
    return std::numeric_limits<size_t>::max();
  return n;
}

void check_livelink_names(const std::string& device_id, const std::string& subject) {
  using livelink_detail::is_utf8;
  const size_t bytes = livelink_packet_bytes(device_id, subject);
  if (bytes > kLiveLinkMaxPacketBytes) {
    const size_t room = kLiveLinkMaxPacketBytes - livelink_detail::kFixedBytes;
    throw DataError("Live Link subject name " + quote(escape_invalid_utf8(subject)) + " is " +
                    std::to_string(subject.size()) + " bytes (device id " + std::to_string(device_id.size()) +
                    " bytes): its packets would be " + std::to_string(bytes) + " bytes, more than the " +
                    std::to_string(kLiveLinkMaxPacketBytes) +
                    " bytes Unreal's Live Link Face source accepts (it drops longer ones); use a subject "
                    "name of at most " +
                    std::to_string(device_id.size() < room ? room - device_id.size() : 0) + " bytes");
  }
  if (!is_utf8(subject))
    throw DataError("Live Link subject name " + quote(escape_invalid_utf8(subject)) +
                    " is not valid UTF-8 (Unreal reads it as UTF-8)");
  if (!is_utf8(device_id))
    throw DataError("Live Link device id " + quote(escape_invalid_utf8(device_id)) +
                    " is not valid UTF-8 (Unreal reads it as UTF-8)");
}

std::string escape_invalid_utf8(const std::string& s) {
  std::string out;
  out.reserve(s.size());
  for (size_t i = 0; i < s.size();) {
    const size_t n = livelink_detail::utf8_sequence(s, i);
    if (n == 0) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", static_cast<unsigned char>(s[i]));
      out += buf;
      ++i;
    } else {
      out.append(s, i, n);
      i += n;
    }
  }
  return out;
}

std::string livelink_text_problem(const LiveLinkPacket& p) {
  if (!livelink_detail::is_utf8(p.device_id))
    return "the device id " + quote(escape_invalid_utf8(p.device_id)) + " is not UTF-8";
  if (!livelink_detail::is_utf8(p.subject))
    return "the subject name " + quote(escape_invalid_utf8(p.subject)) + " is not UTF-8";
  return "";
}

double LiveLinkPacket::seconds() const {
  return (static_cast<double>(frame) + subframe) * rate_denominator / rate_numerator;
}

std::string encode_livelink_packet(const LiveLinkPacket& p) {
  using namespace livelink_detail;
  if (p.rate_numerator <= 0 || p.rate_denominator <= 0)
    throw DataError("Live Link packet: the frame rate " + std::to_string(p.rate_numerator) + "/" +
                    std::to_string(p.rate_denominator) + " is not positive");
  for (int i = 0; i < kLiveLinkValues; ++i)
    if (!std::isfinite(p.values[static_cast<size_t>(i)]))
      throw DataError(std::string("Live Link packet: value ") + std::to_string(i) + " (" + value_name(i) +
                      ") is not finite");
  if (!std::isfinite(p.subframe)) throw DataError("Live Link packet: the sub-frame is not finite");
  check_livelink_names(p.device_id, p.subject);
  std::string out;
  out.reserve(livelink_packet_bytes(p.device_id, p.subject));
  out.push_back(static_cast<char>(p.version));
  put_string(out, p.device_id);
  put_string(out, p.subject);
  put_u32(out, static_cast<uint32_t>(p.frame));
  put_f32(out, p.subframe);
  put_u32(out, static_cast<uint32_t>(p.rate_numerator));
  put_u32(out, static_cast<uint32_t>(p.rate_denominator));
  out.push_back(static_cast<char>(kLiveLinkValues));
  for (float v : p.values) put_f32(out, v);
  return out;
}

LiveLinkPacket parse_livelink_packet(const std::string& bytes, const std::string& name, size_t start,
                                     size_t* consumed) {
  using namespace livelink_detail;
  if (start > bytes.size())
    throw FormatError::at_offset(name, static_cast<int64_t>(std::min<size_t>(start, INT64_MAX)),
                                 "Live Link packet: start " + std::to_string(start) + " is past the " +
                                     std::to_string(bytes.size()) + " bytes");
  Reader r(bytes, name, start);
  LiveLinkPacket p;
  p.version = r.u8("the version");
  if (p.version != kLiveLinkVersion)
    throw FormatError::at_offset(name, static_cast<int64_t>(start),
                                 "Live Link packet version " + std::to_string(p.version) + ", expected " +
                                     std::to_string(kLiveLinkVersion));
  p.device_id = r.str("device id");
  p.subject = r.str("subject name");
  const size_t time_at = r.offset();
  p.frame = static_cast<int32_t>(r.u32("the frame number"));
  p.subframe = r.f32("the sub-frame");
  p.rate_numerator = static_cast<int32_t>(r.u32("the rate numerator"));
  p.rate_denominator = static_cast<int32_t>(r.u32("the rate denominator"));
  if (p.rate_numerator <= 0 || p.rate_denominator <= 0 || !std::isfinite(p.subframe))
    throw FormatError::at_offset(name, static_cast<int64_t>(time_at),
                                 "Live Link packet: bad frame time (rate " +
                                     std::to_string(p.rate_numerator) + "/" +
                                     std::to_string(p.rate_denominator) + ")");
  const size_t count_at = r.offset();
  const uint8_t count = r.u8("the value count");
  if (count != kLiveLinkValues)
    throw FormatError::at_offset(name, static_cast<int64_t>(count_at),
                                 "Live Link packet: " + std::to_string(count) + " values, expected " +
                                     std::to_string(kLiveLinkValues));
  for (int i = 0; i < kLiveLinkValues; ++i) {
    const size_t at = r.offset();
    const float v = r.f32("the values");
    if (!std::isfinite(v))
      throw FormatError::at_offset(name, static_cast<int64_t>(at),
                                   std::string("Live Link packet: value ") + std::to_string(i) + " (" +
                                       value_name(i) + ") is not finite");
    p.values[static_cast<size_t>(i)] = v;
  }
  if (consumed != nullptr) {
    *consumed = r.offset() - start;
    return p;
  }
  if (r.offset() != bytes.size())
    throw FormatError::at_offset(
        name, static_cast<int64_t>(r.offset()),
        "Live Link packet: " + std::to_string(bytes.size() - r.offset()) + " byte(s) after the values");
  return p;
}

std::vector<LiveLinkPacket> parse_livelink_capture(const std::string& bytes, const std::string& name) {
  std::vector<LiveLinkPacket> out;
  size_t at = 0;
  while (at < bytes.size()) {
    size_t used = 0;
    out.push_back(parse_livelink_packet(bytes, name, at, &used));
    at += used;
  }
  return out;
}

}  // namespace phonemenet
