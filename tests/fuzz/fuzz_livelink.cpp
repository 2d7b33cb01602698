// libFuzzer target: Live Link Face packets (formats/livelink.h). parse_livelink_packet and
// parse_livelink_capture must decode or throw FormatError; a decoded packet whose names Unreal can
// read encodes back to the same bytes; escaped names are always valid UTF-8 (what `listen` prints as
// JSON: an invalid name once ended it).
#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/livelink.h"

namespace {

void check_names(const phonemenet::LiveLinkPacket& p) {
  // dump() throws on invalid UTF-8: the escaped names must never make it throw.
  const std::string a = phonemenet::escape_invalid_utf8(p.device_id),
                    b = phonemenet::escape_invalid_utf8(p.subject);
  (void)nlohmann::json{{"device", a}, {"subject", b}}.dump();
  if (phonemenet::livelink_text_problem(p).empty() && (a != p.device_id || b != p.subject)) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  try {
    const phonemenet::LiveLinkPacket p = phonemenet::parse_livelink_packet(bytes, "fuzz");
    check_names(p);
    bool sendable = true;
    try {
      phonemenet::check_livelink_names(p.device_id, p.subject);
    } catch (const phonemenet::DataError&) {
      sendable = false;
    }
    if (sendable && phonemenet::encode_livelink_packet(p) != bytes) __builtin_trap();
  } catch (const phonemenet::FormatError&) {
  }
  try {
    for (const auto& p : phonemenet::parse_livelink_capture(bytes, "fuzz")) check_names(p);
  } catch (const phonemenet::FormatError&) {
  }
  try {
    size_t used = 0;
    const size_t start = size > 0 ? data[0] : 0;  // may lie past the end
    phonemenet::parse_livelink_packet(bytes, "fuzz", start, &used);
    if (used == 0 || start + used > size) __builtin_trap();
  } catch (const phonemenet::FormatError&) {
  }
  return 0;
}
