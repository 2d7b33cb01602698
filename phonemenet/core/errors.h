#pragma once
/// Error types thrown by the library. Library code throws, it does not log;
/// executables catch `std::exception`, print one `error: ...` line and exit 1.
///
/// Every message names where the problem is (file, line/offset, key path) and
/// the offending value, e.g.
///   ConfigError: "experiments/x.yaml:12: model.vqvae.hiden: unknown key; did you mean 'hidden'?"
///   FormatError: "take.csv:3: column 'JawOpen': expected a number, got 'abc'"
///   DataError:   "subjects/s01/u07.csv: 212 frames but the alignment covers 180"
#include <cstdint>
#include <stdexcept>
#include <string>

namespace phonemenet {

/// Base of all project errors.
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A configuration file, key or override is wrong.
class ConfigError : public Error {
 public:
  using Error::Error;
};

/// A file's bytes do not match its format. `where` is the file name (or
/// "<buffer>"), `line` a 1-based line (0 = none), `offset` a byte offset
/// (-1 = none). The message reads "where:line: what" or "where@offset: what".
class FormatError : public Error {
 public:
  FormatError(const std::string& where, int64_t line, const std::string& what);
  static FormatError at_offset(const std::string& where, int64_t offset, const std::string& what);
  const std::string& where() const { return where_; }
  int64_t line() const { return line_; }
  int64_t offset() const { return offset_; }

 private:
  FormatError(std::string message, std::string where, int64_t line, int64_t offset);
  std::string where_;
  int64_t line_ = 0;
  int64_t offset_ = -1;
};

/// Data is well formed but inconsistent (frame counts, vertex counts, missing files).
class DataError : public Error {
 public:
  using Error::Error;
};

/// Quote a value for an error message: 'abc' (control characters escaped, long values cut).
std::string quote(const std::string& value, size_t max_len = 60);

/// One line for any exception: strips c10's backtrace from torch errors.
std::string describe_exception(const std::exception& e);

}  // namespace phonemenet
