#pragma once
/// ASCII string helpers shared by every room (codecs, corpora, text front end, CLI).
/// Byte-wise and locale-independent: only ASCII letters change case and only ASCII
/// whitespace (space, \t, \r, \n, \v, \f) is trimmed, so UTF-8 text passes through untouched.
#include <string>
#include <string_view>
#include <vector>

namespace phonemenet {

/// `s` without leading and trailing ASCII whitespace.
std::string trim(std::string_view s);

/// `s` with A-Z mapped to a-z (other bytes unchanged).
std::string to_lower(std::string_view s);

/// `s` with a-z mapped to A-Z (other bytes unchanged).
std::string to_upper(std::string_view s);

/// True when `s` begins / ends with `part`.
bool starts_with(std::string_view s, std::string_view part);
bool ends_with(std::string_view s, std::string_view part);

/// Pieces of `s` between occurrences of `sep` (empty pieces kept: "a,,b" → {"a", "", "b"};
/// "" → {""}).
std::vector<std::string> split(std::string_view s, char sep);

/// Pieces of `s` separated by runs of ASCII whitespace (no empty pieces).
std::vector<std::string> split_whitespace(std::string_view s);

/// Lines of `text` without their terminators; "\r\n" and "\n" both end a line; a final line
/// without a terminator is kept, a trailing terminator adds no empty line.
std::vector<std::string> split_lines(std::string_view text);

/// `parts` joined with `sep` between them.
std::string join(const std::vector<std::string>& parts, std::string_view sep);

/// `s` as one word for a POSIX shell: as it is when it holds only [A-Za-z0-9_./=:,+-] (and is not
/// empty), else in single quotes (a quote inside becomes '\'').
std::string shell_quote(std::string_view s);

}  // namespace phonemenet
