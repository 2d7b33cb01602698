#pragma once
/// Whole-file byte I/O and UTF-8 encoding shared by the codecs. Readers parse byte
/// buffers; these are the only places that touch the file system for them.
#include <cstdint>
#include <string>
#include <vector>

namespace phonemenet {

/// All bytes of a file. DataError "path: cannot open file: <reason>" / "path: read error".
std::string read_file_bytes(const std::string& path);
/// The lines of a text file (`--text-file`: one sentence a line), each trimmed, the empty ones
/// dropped. DataError naming the file when it cannot be read or has no non-empty line.
std::vector<std::string> read_text_lines(const std::string& path);

/// Replaces a file's contents. DataError "path: cannot open for writing: <reason>" /
/// "path: write failed".
void write_file_bytes(const std::string& path, const std::string& bytes);

/// Writes `bytes` to `path` complete or not at all (write_output with OutputLink::kReplace, see
/// core/output.h: a temporary file beside it + fsync + rename + fsync(dir); a FIFO or device node is
/// written into, never replaced). Creates the parent folder. Throws DataError naming the path on failure.
void write_file_atomic(const std::string& path, const std::string& bytes);

/// 64-bit FNV-1a hash of `bytes`, continuing from `h` (chain calls to hash several strings).
/// Stable across runs and platforms: used for cache fingerprints and seeded orderings.
uint64_t fnv1a_64(const std::string& bytes, uint64_t h = 1469598103934665603ULL);
/// The same over `n` raw bytes at `data` (no copy: content checksums of tensors and caches).
uint64_t fnv1a_64(const void* data, size_t n, uint64_t h = 1469598103934665603ULL);
/// A 64-bit hash as 16 lower-case hex digits (how fingerprints and checksums are stored).
std::string hex64(uint64_t h);

/// The UTF-8 text of a file's bytes: a UTF-8 BOM is stripped, UTF-16 LE/BE with a BOM is converted,
/// anything else is returned as it is. FormatError naming `name` and the byte offset for an odd byte
/// count or an unpaired surrogate. (Praat and Excel write UTF-16 TextGrids and CSVs.)
std::string text_as_utf8(const std::string& bytes, const std::string& name);

/// Appends the UTF-8 encoding of one code point (U+0000..U+10FFFF) to `out`.
void append_utf8(std::string& out, char32_t code_point);

}  // namespace phonemenet
