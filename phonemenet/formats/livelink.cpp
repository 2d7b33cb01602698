// Live Link Face UDP packets (see livelink.h).
#include "phonemenet/formats/livelink.h"

#include <cmath>
#include <cstring>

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

void put_string(std::string& out, const std::string& s, const char* what) {
  if (s.size() > 65536)
    throw DataError(std::string("Live Link packet: the ") + what + " is longer than 64 KiB");
  put_u32(out, static_cast<uint32_t>(s.size()));
  out += s;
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
    if (b_.size() - at_ < n)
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
  std::string out;
  out.reserve(1 + 8 + p.device_id.size() + p.subject.size() + 16 + 1 + 4 * kLiveLinkValues);
  out.push_back(static_cast<char>(p.version));
  put_string(out, p.device_id, "device id");
  put_string(out, p.subject, "subject name");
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
