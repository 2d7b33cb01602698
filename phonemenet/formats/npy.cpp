// NPY codec: a strict reader (every byte range checked before it is touched) and a writer numpy reads.
#include "phonemenet/formats/npy.h"

#include <nlohmann/json.hpp>
#include <torch/types.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/tensor_bytes.h"

namespace phonemenet {
namespace tensor_io_detail {

// ---------------------------------------------------------------- NPY header literal

// A tiny parser for the Python dict literal of an .npy header:
//   {'descr': '<f4', 'fortran_order': False, 'shape': (3, 4), }
struct NpyHeader {
  std::string descr;
  bool fortran = false;
  std::vector<int64_t> shape;
};

class NpyHeaderParser {
 public:
  NpyHeaderParser(const std::string& text, const std::string& name, int64_t base)
      : s_(text), name_(name), base_(base) {}

  NpyHeader parse() {
    NpyHeader h;
    bool have_descr = false, have_fortran = false, have_shape = false;
    skip_ws();
    expect('{');
    while (true) {
      skip_ws();
      if (peek() == '}') {
        ++i_;
        break;
      }
      const size_t key_at = i_;
      const std::string key = parse_string();
      skip_ws();
      expect(':');
      skip_ws();
      if (key == "descr") {
        if (have_descr) fail(key_at, "duplicate key " + quote(key));
        if (peek() != '\'' && peek() != '"')
          fail(i_, "'descr' must be a simple dtype string (structured dtypes are unsupported), got " +
                       quote(s_.substr(i_, 20)));
        h.descr = parse_string();
        have_descr = true;
      } else if (key == "fortran_order") {
        if (have_fortran) fail(key_at, "duplicate key " + quote(key));
        h.fortran = parse_bool();
        have_fortran = true;
      } else if (key == "shape") {
        if (have_shape) fail(key_at, "duplicate key " + quote(key));
        h.shape = parse_shape();
        have_shape = true;
      } else {
        fail(key_at, "unknown header key " + quote(key) + " (expected 'descr', 'fortran_order', 'shape')");
      }
      skip_ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      skip_ws();
      expect('}');
      break;
    }
    skip_ws();
    if (i_ != s_.size()) fail(i_, "unexpected text after the header dict: " + quote(s_.substr(i_)));
    if (!have_descr) fail(0, "header lacks 'descr'");
    if (!have_fortran) fail(0, "header lacks 'fortran_order'");
    if (!have_shape) fail(0, "header lacks 'shape'");
    return h;
  }

 private:
  [[noreturn]] void fail(size_t at, const std::string& what) const {
    throw FormatError::at_offset(name_, base_ + static_cast<int64_t>(at), what);
  }
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void skip_ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\n' || s_[i_] == '\t' || s_[i_] == '\r')) ++i_;
  }
  void expect(char c) {
    if (peek() != c) {
      fail(i_, std::string("expected '") + c + "' in header, got " +
                   (i_ < s_.size() ? quote(s_.substr(i_, 20)) : std::string("end of header")));
    }
    ++i_;
  }
  std::string parse_string() {
    const char q = peek();
    if (q != '\'' && q != '"')
      fail(i_, "expected a quoted string in header, got " + quote(s_.substr(i_, 20)));
    const size_t start = ++i_;
    while (i_ < s_.size() && s_[i_] != q) {
      if (s_[i_] == '\\') fail(i_, "escape sequences are not supported in header strings");
      ++i_;
    }
    if (i_ >= s_.size()) fail(start - 1, "unterminated string in header");
    return s_.substr(start, i_++ - start);
  }
  bool parse_bool() {
    if (s_.compare(i_, 4, "True") == 0) {
      i_ += 4;
      return true;
    }
    if (s_.compare(i_, 5, "False") == 0) {
      i_ += 5;
      return false;
    }
    fail(i_, "'fortran_order' must be True or False, got " + quote(s_.substr(i_, 20)));
  }
  std::vector<int64_t> parse_shape() {
    std::vector<int64_t> shape;
    expect('(');
    while (true) {
      skip_ws();
      if (peek() == ')') {
        ++i_;
        break;
      }
      const size_t at = i_;
      int64_t v = 0;
      if (!(peek() >= '0' && peek() <= '9'))
        fail(at, "shape entries must be non-negative integers, got " + quote(s_.substr(at, 20)));
      while (peek() >= '0' && peek() <= '9') {
        if (v > (std::numeric_limits<int64_t>::max() - 9) / 10)
          fail(at, "shape entry too large: " + quote(s_.substr(at, 24)));
        v = v * 10 + (peek() - '0');
        ++i_;
      }
      if (peek() == 'L') ++i_;  // Python 2 long suffix
      shape.push_back(v);
      skip_ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      skip_ws();
      expect(')');
      break;
    }
    if (shape.size() > 64)
      fail(0, "shape has " + std::to_string(shape.size()) + " dimensions, at most 64 supported");
    return shape;
  }

  const std::string& s_;
  const std::string& name_;
  int64_t base_;
  size_t i_ = 0;
};

// 'f4' -> float32, etc. (kind + size after the byte-order character).
bool npy_dtype(const std::string& code, DtypeCode& out) {
  static const std::vector<std::pair<std::string, DtypeCode>> table = {
      {"f4", {torch::kFloat32, 4}}, {"f8", {torch::kFloat64, 8}}, {"f2", {torch::kFloat16, 2}},
      {"i1", {torch::kInt8, 1}},    {"i2", {torch::kInt16, 2}},   {"i4", {torch::kInt32, 4}},
      {"i8", {torch::kInt64, 8}},   {"u1", {torch::kUInt8, 1}},   {"b1", {torch::kBool, 1}}};
  for (const auto& [k, v] : table) {
    if (k == code) {
      out = v;
      return true;
    }
  }
  return false;
}

std::string npy_descr(torch::ScalarType t) {
  switch (t) {
    case torch::kFloat32:
      return "<f4";
    case torch::kFloat64:
      return "<f8";
    case torch::kFloat16:
      return "<f2";
    case torch::kInt8:
      return "|i1";
    case torch::kInt16:
      return "<i2";
    case torch::kInt32:
      return "<i4";
    case torch::kInt64:
      return "<i8";
    case torch::kUInt8:
      return "|u1";
    case torch::kBool:
      return "|b1";
    default:
      throw std::invalid_argument(std::string("encode_npy: unsupported dtype ") + c10::toString(t));
  }
}

}  // namespace tensor_io_detail

// ====================================================================== NPY

torch::Tensor parse_npy(const std::string& bytes, const std::string& name) {
  namespace d = tensor_io_detail;
  static const char kMagic[] = "\x93NUMPY";
  if (bytes.size() < 10 || bytes.compare(0, 6, kMagic, 6) != 0) {
    throw FormatError::at_offset(
        name, 0, "not an .npy file: expected magic '\\x93NUMPY', got " + quote(bytes.substr(0, 6)));
  }
  const int major = static_cast<unsigned char>(bytes[6]);
  const int minor = static_cast<unsigned char>(bytes[7]);
  if ((major != 1 && major != 2 && major != 3) || minor != 0) {
    throw FormatError::at_offset(name, 6,
                                 "unsupported .npy version " + std::to_string(major) + "." +
                                     std::to_string(minor) + " (expected 1.0, 2.0 or 3.0)");
  }
  const int len_bytes = major == 1 ? 2 : 4;
  const size_t header_start = 8 + static_cast<size_t>(len_bytes);
  if (bytes.size() < header_start) {
    throw FormatError::at_offset(name, 8, "file ends inside the header length field");
  }
  const uint64_t header_len = d::load_le(bytes, 8, len_bytes);
  if (header_len > bytes.size() - header_start) {
    throw FormatError::at_offset(name, 8,
                                 "header length " + std::to_string(header_len) +
                                     " runs past the end of the " + std::to_string(bytes.size()) +
                                     "-byte file");
  }
  const std::string header = bytes.substr(header_start, header_len);
  const d::NpyHeader h = d::NpyHeaderParser(header, name, static_cast<int64_t>(header_start)).parse();

  const int64_t descr_at = static_cast<int64_t>(header_start + header.find(h.descr));
  if (h.descr.size() < 2) throw FormatError::at_offset(name, descr_at, "unsupported dtype " + quote(h.descr));
  const char order = h.descr[0];
  d::DtypeCode dc{};
  if ((order != '<' && order != '>' && order != '|' && order != '=') ||
      !d::npy_dtype(h.descr.substr(1), dc)) {
    throw FormatError::at_offset(name, descr_at,
                                 "unsupported dtype " + quote(h.descr) +
                                     " (expected one of f2 f4 f8 i1 i2 i4 i8 u1 b1 with '<', '>' or '|')");
  }
  if (order == '|' && dc.itemsize > 1) {
    throw FormatError::at_offset(name, descr_at,
                                 "dtype " + quote(h.descr) + " needs a byte order ('<' or '>')");
  }
  const bool swap = order == '>' && dc.itemsize > 1;

  const size_t data_start = header_start + header_len;
  const uint64_t available = bytes.size() - data_start;
  std::string shape_text;
  for (int64_t s : h.shape) shape_text += (shape_text.empty() ? "" : ", ") + std::to_string(s);
  if (!d::empty_shape_fits(h.shape, dc.itemsize)) {
    const size_t shape_at = header.find("shape");
    throw FormatError::at_offset(
        name, static_cast<int64_t>(header_start + (shape_at == std::string::npos ? 0 : shape_at)),
        "shape (" + shape_text + ") of " + quote(h.descr) +
            " is empty, but its other dimensions multiply past 2^63 bytes (no array can have "
            "that shape)");
  }
  const int64_t numel = d::bounded_numel(h.shape, available / static_cast<uint64_t>(dc.itemsize) + 1);
  const uint64_t needed = numel < 0 ? std::numeric_limits<uint64_t>::max()
                                    : static_cast<uint64_t>(numel) * static_cast<uint64_t>(dc.itemsize);
  if (needed != available) {
    throw FormatError::at_offset(name, static_cast<int64_t>(data_start),
                                 "shape (" + shape_text + ") of " + quote(h.descr) + " needs " +
                                     (numel < 0 ? std::string("more") : std::to_string(needed)) +
                                     " data bytes, file has " + std::to_string(available));
  }
  if (!h.fortran) {
    return d::tensor_from_bytes(bytes.data() + data_start, h.shape, dc.dtype, swap, name,
                                static_cast<int64_t>(data_start));
  }
  // Fortran order: the bytes are the C-order layout of the reversed shape; transpose back.
  std::vector<int64_t> rev(h.shape.rbegin(), h.shape.rend());
  torch::Tensor t = d::tensor_from_bytes(bytes.data() + data_start, rev, dc.dtype, swap, name,
                                         static_cast<int64_t>(data_start));
  std::vector<int64_t> perm(rev.size());
  for (size_t i = 0; i < perm.size(); ++i) perm[i] = static_cast<int64_t>(perm.size() - 1 - i);
  return t.permute(perm).contiguous();
}

torch::Tensor read_npy(const std::string& path) {
  return parse_npy(read_file_bytes(path), path);
}

std::string encode_npy(const torch::Tensor& t) {
  namespace d = tensor_io_detail;
  TORCH_CHECK(t.defined(), "encode_npy: undefined tensor");
  const std::string descr = d::npy_descr(t.scalar_type());
  const torch::Tensor c = t.detach().cpu().contiguous();
  std::string dict = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': (";
  for (int64_t i = 0; i < c.dim(); ++i)
    dict += std::to_string(c.size(i)) + (c.dim() == 1 || i + 1 < c.dim() ? "," : "") +
            (i + 1 < c.dim() ? " " : "");
  dict += "), }";
  // Pad with spaces so that magic + version + length + dict + '\n' is a multiple of 64.
  int major = 1;
  size_t prefix = 10;
  if ((prefix + dict.size() + 1 + 63) / 64 * 64 - prefix > 65535) {
    major = 2;
    prefix = 12;
  }
  const size_t total = (prefix + dict.size() + 1 + 63) / 64 * 64;
  dict.append(total - prefix - dict.size() - 1, ' ');
  dict.push_back('\n');
  std::string out("\x93NUMPY", 6);
  out.push_back(static_cast<char>(major));
  out.push_back('\0');
  d::store_le(out, dict.size(), major == 1 ? 2 : 4);
  out += dict;
  const size_t nbytes = static_cast<size_t>(c.numel()) * static_cast<size_t>(c.element_size());
  if (nbytes > 0) out.append(static_cast<const char*>(c.data_ptr()), nbytes);
  return out;
}

void write_npy(const std::string& path, const torch::Tensor& t) {
  write_file_bytes(path, encode_npy(t));
}

}  // namespace phonemenet
