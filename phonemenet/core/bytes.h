#pragma once
/// Whole-file byte I/O and UTF-8 encoding shared by the codecs. Readers parse byte
/// buffers; these are the only places that touch the file system for them.
#include <string>

namespace phonemenet {

/// All bytes of a file. DataError "path: cannot open file: <reason>" / "path: read error".
std::string read_file_bytes(const std::string& path);

/// Replaces a file's contents. DataError "path: cannot open for writing: <reason>" /
/// "path: write failed".
void write_file_bytes(const std::string& path, const std::string& bytes);

/// Appends the UTF-8 encoding of one code point (U+0000..U+10FFFF) to `out`.
void append_utf8(std::string& out, char32_t code_point);

}  // namespace phonemenet
