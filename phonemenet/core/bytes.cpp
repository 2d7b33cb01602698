#include "phonemenet/core/bytes.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

std::string read_file_bytes(const std::string& path) {
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw DataError(path + ": is a folder, not a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DataError(path + ": cannot open file: " + std::strerror(errno));
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw DataError(path + ": read error");
  return ss.str();
}

std::vector<std::string> read_text_lines(const std::string& path) {
  std::vector<std::string> out;
  for (const std::string& line : split_lines(read_file_bytes(path)))
    if (!trim(line).empty()) out.push_back(trim(line));
  if (out.empty()) throw DataError(path + ": no text (every line is empty)");
  return out;
}

void write_file_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw DataError(path + ": cannot open for writing: " + std::strerror(errno));
  errno = 0;
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out)
    throw DataError(path + ": writing " + std::to_string(bytes.size()) +
                    " bytes failed: " + (errno != 0 ? std::strerror(errno) : "unknown reason"));
}

void write_file_atomic(const std::string& path, const std::string& bytes) {
  write_output(path, bytes, OutputLink::kReplace);
}

uint64_t fnv1a_64(const std::string& bytes, uint64_t h) {
  return fnv1a_64(bytes.data(), bytes.size(), h);
}

std::string hex64(uint64_t h) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

uint64_t fnv1a_64(const void* data, size_t n, uint64_t h) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 1099511628211ULL;
  }
  return h;
}

void append_utf8(std::string& out, char32_t cp) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xC0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xE0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  } else {
    out += static_cast<char>(0xF0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3F));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3F));
    out += static_cast<char>(0x80 | (cp & 0x3F));
  }
}

std::string text_as_utf8(const std::string& bytes, const std::string& name) {
  auto byte = [&](size_t i) { return static_cast<unsigned char>(bytes[i]); };
  if (bytes.size() >= 3 && byte(0) == 0xEF && byte(1) == 0xBB && byte(2) == 0xBF) return bytes.substr(3);
  const bool le = bytes.size() >= 2 && byte(0) == 0xFF && byte(1) == 0xFE;
  const bool be = bytes.size() >= 2 && byte(0) == 0xFE && byte(1) == 0xFF;
  if (!le && !be) return bytes;
  if (bytes.size() % 2 != 0)
    throw FormatError::at_offset(name, static_cast<int64_t>(bytes.size() - 1),
                                 "UTF-16 file with an odd byte count");
  std::string out;
  out.reserve(bytes.size() / 2);
  auto unit = [&](size_t i) -> uint32_t {
    return le ? (byte(i) | (static_cast<uint32_t>(byte(i + 1)) << 8))
              : ((static_cast<uint32_t>(byte(i)) << 8) | byte(i + 1));
  };
  for (size_t i = 2; i < bytes.size(); i += 2) {
    uint32_t u = unit(i);
    if (u >= 0xD800 && u <= 0xDBFF) {
      if (i + 3 >= bytes.size() || unit(i + 2) < 0xDC00 || unit(i + 2) > 0xDFFF)
        throw FormatError::at_offset(name, static_cast<int64_t>(i), "unpaired UTF-16 high surrogate");
      u = 0x10000 + ((u - 0xD800) << 10) + (unit(i + 2) - 0xDC00);
      i += 2;
    } else if (u >= 0xDC00 && u <= 0xDFFF) {
      throw FormatError::at_offset(name, static_cast<int64_t>(i), "unpaired UTF-16 low surrogate");
    }
    append_utf8(out, static_cast<char32_t>(u));
  }
  return out;
}

}  // namespace phonemenet
