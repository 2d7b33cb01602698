#include "phonemenet/core/errors.h"

#include <c10/util/Exception.h>

#include <cstdio>

namespace phonemenet {

FormatError::FormatError(std::string message, std::string where, int64_t line, int64_t offset)
    : Error(std::move(message)), where_(std::move(where)), line_(line), offset_(offset) {}

FormatError::FormatError(const std::string& where, int64_t line, const std::string& what)
    : FormatError(line > 0 ? where + ":" + std::to_string(line) + ": " + what : where + ": " + what, where,
                  line, -1) {}

FormatError FormatError::at_offset(const std::string& where, int64_t offset, const std::string& what) {
  return FormatError(where + "@" + std::to_string(offset) + ": " + what, where, 0, offset);
}

std::string quote(const std::string& value, size_t max_len) {
  std::string out = "'";
  size_t n = 0;
  for (unsigned char c : value) {
    if (n++ >= max_len) {
      out += "...";
      break;
    }
    if (c == '\n') {
      out += "\\n";
    } else if (c == '\r') {
      out += "\\r";
    } else if (c == '\t') {
      out += "\\t";
    } else if (c < 0x20 || c == 0x7f) {
      char buf[8];
      std::snprintf(buf, sizeof(buf), "\\x%02x", c);
      out += buf;
    } else {
      out += static_cast<char>(c);
    }
  }
  return out + "'";
}

std::string describe_exception(const std::exception& e) {
  if (auto* ce = dynamic_cast<const c10::Error*>(&e)) {
    std::string msg = ce->what_without_backtrace();
    // c10 appends "(Triggered internally at ...)" / newlines; keep the first line.
    auto nl = msg.find('\n');
    if (nl != std::string::npos) msg = msg.substr(0, nl);
    return msg;
  }
  return e.what();
}

}  // namespace phonemenet
