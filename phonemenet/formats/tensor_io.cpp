// NPY and safetensors codecs: strict readers (every byte range checked before it is
// touched) and writers that numpy / safetensors read.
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
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/safetensors.h"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "phonemenet/formats/tensor_io.cpp assumes a little endian host"
#endif

namespace phonemenet {
namespace tensor_io_detail {

uint64_t load_le(const std::string& b, size_t at, int n) {
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(b[at + static_cast<size_t>(i)]);
  return v;
}

void store_le(std::string& out, uint64_t v, int n) {
  for (int i = 0; i < n; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}

// numel of `shape`, or -1 when it exceeds `limit` (so hostile shapes cannot overflow).
int64_t bounded_numel(const std::vector<int64_t>& shape, uint64_t limit) {
  uint64_t n = 1;
  for (int64_t d : shape) {
    if (d == 0) return 0;
  }
  for (int64_t d : shape) {
    const auto ud = static_cast<uint64_t>(d);
    if (n > limit / ud) return -1;
    n *= ud;
  }
  return static_cast<int64_t>(n);
}

// Copies `count` elements of `itemsize` bytes into a fresh tensor, swapping bytes if asked;
// bool bytes must be 0 or 1 (torch bool tensors must not hold other values).
torch::Tensor tensor_from_bytes(const char* data, const std::vector<int64_t>& shape, torch::ScalarType dtype,
                                bool swap, const std::string& name, int64_t offset) {
  torch::Tensor t = torch::empty(shape, torch::TensorOptions().dtype(dtype));
  const auto itemsize = static_cast<size_t>(t.element_size());
  const auto count = static_cast<size_t>(t.numel());
  auto* dst = static_cast<char*>(t.data_ptr());
  if (count == 0) return t;
  std::memcpy(dst, data, count * itemsize);
  if (swap && itemsize > 1) {
    for (size_t i = 0; i < count; ++i) std::reverse(dst + i * itemsize, dst + (i + 1) * itemsize);
  }
  if (dtype == torch::kBool) {
    for (size_t i = 0; i < count; ++i) {
      const auto v = static_cast<unsigned char>(dst[i]);
      if (v > 1) {
        throw FormatError::at_offset(name, offset + static_cast<int64_t>(i),
                                     "bool element " + std::to_string(i) + " has byte value " +
                                         std::to_string(v) + ", expected 0 or 1");
      }
    }
  }
  return t;
}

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

struct DtypeCode {
  torch::ScalarType dtype;
  int itemsize;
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

// ---------------------------------------------------------------- safetensors dtypes

bool st_dtype(const std::string& code, DtypeCode& out) {
  static const std::vector<std::pair<std::string, DtypeCode>> table = {
      {"F32", {torch::kFloat32, 4}},   {"F64", {torch::kFloat64, 8}}, {"F16", {torch::kFloat16, 2}},
      {"BF16", {torch::kBFloat16, 2}}, {"I64", {torch::kInt64, 8}},   {"I32", {torch::kInt32, 4}},
      {"I16", {torch::kInt16, 2}},     {"I8", {torch::kInt8, 1}},     {"U8", {torch::kUInt8, 1}},
      {"BOOL", {torch::kBool, 1}}};
  for (const auto& [k, v] : table) {
    if (k == code) {
      out = v;
      return true;
    }
  }
  return false;
}

std::string st_code(torch::ScalarType t) {
  switch (t) {
    case torch::kFloat32:
      return "F32";
    case torch::kFloat64:
      return "F64";
    case torch::kFloat16:
      return "F16";
    case torch::kBFloat16:
      return "BF16";
    case torch::kInt64:
      return "I64";
    case torch::kInt32:
      return "I32";
    case torch::kInt16:
      return "I16";
    case torch::kInt8:
      return "I8";
    case torch::kUInt8:
      return "U8";
    case torch::kBool:
      return "BOOL";
    default:
      throw std::invalid_argument(std::string("encode_safetensors: unsupported dtype ") + c10::toString(t));
  }
}

using OrderedJson = nlohmann::ordered_json;

// Byte offset (in the file) of the first occurrence of "key" in the JSON header, or the
// header start when it cannot be located (escaped names).
int64_t key_offset(const std::string& header, const std::string& key, size_t from = 0) {
  const auto pos = header.find("\"" + key + "\"", from);
  return 8 + static_cast<int64_t>(pos == std::string::npos ? 0 : pos);
}

std::string dump_short(const OrderedJson& j) {
  return quote(j.dump(), 60);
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
  const int64_t numel = d::bounded_numel(h.shape, available / static_cast<uint64_t>(dc.itemsize) + 1);
  const uint64_t needed = numel < 0 ? std::numeric_limits<uint64_t>::max()
                                    : static_cast<uint64_t>(numel) * static_cast<uint64_t>(dc.itemsize);
  if (needed != available) {
    std::string shape_text;
    for (int64_t s : h.shape) shape_text += (shape_text.empty() ? "" : ", ") + std::to_string(s);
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

// ====================================================================== safetensors

const torch::Tensor* SafetensorsFile::find(const std::string& name) const {
  for (const auto& [n, t] : tensors) {
    if (n == name) return &t;
  }
  return nullptr;
}

SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& name) {
  namespace d = tensor_io_detail;
  using d::OrderedJson;
  if (bytes.size() < 8) {
    throw FormatError::at_offset(
        name, 0,
        "file has " + std::to_string(bytes.size()) + " bytes, too short for the 8-byte header length");
  }
  const uint64_t n = d::load_le(bytes, 0, 8);
  if (n > bytes.size() - 8) {
    throw FormatError::at_offset(
        name, 0,
        "header length " + std::to_string(n) + " is beyond the file size " + std::to_string(bytes.size()));
  }
  const std::string header = bytes.substr(8, n);
  const uint64_t data_start = 8 + n;
  const uint64_t data_size = bytes.size() - data_start;

  // Duplicate keys at any depth are errors (JSON parsers silently keep one of them).
  std::vector<std::set<std::string>> keys;
  OrderedJson::parser_callback_t cb = [&](int, nlohmann::json::parse_event_t ev, OrderedJson& parsed) {
    using E = nlohmann::json::parse_event_t;
    if (ev == E::object_start) {
      keys.emplace_back();
    } else if (ev == E::object_end) {
      if (!keys.empty()) keys.pop_back();
    } else if (ev == E::key && !keys.empty()) {
      const std::string k = parsed.get<std::string>();
      if (!keys.back().insert(k).second) {
        const auto first = header.find("\"" + k + "\"");
        const int64_t at = d::key_offset(header, k, first == std::string::npos ? 0 : first + 1);
        throw FormatError::at_offset(name, at, "duplicate JSON key " + quote(k) + " in header");
      }
    }
    return true;
  };
  OrderedJson j;
  try {
    j = OrderedJson::parse(header, cb);
  } catch (const nlohmann::json::parse_error& e) {
    const int64_t at = 8 + static_cast<int64_t>(e.byte > 0 ? e.byte - 1 : 0);
    std::string msg = e.what();
    const auto colon = msg.find("]: ");
    if (colon != std::string::npos) msg = msg.substr(colon + 3);
    throw FormatError::at_offset(name, at, "header is not valid JSON (" + msg + ")");
  } catch (const nlohmann::json::exception& e) {  // e.g. a number that overflows a double
    std::string msg = e.what();
    const auto colon = msg.find("] ");
    if (colon != std::string::npos) msg = msg.substr(colon + 2);
    throw FormatError::at_offset(name, 8, "header is not valid JSON (" + msg + ")");
  }
  if (!j.is_object()) {
    throw FormatError::at_offset(
        name, 8, std::string("header must be a JSON object, got ") + j.type_name() + " " + d::dump_short(j));
  }

  struct Span {
    uint64_t begin, end;
    std::string name;
  };
  std::vector<Span> spans;
  SafetensorsFile out;
  for (const auto& [key, entry] : j.items()) {
    const int64_t at = d::key_offset(header, key);
    if (key == "__metadata__") {
      if (!entry.is_object()) {
        throw FormatError::at_offset(
            name, at, "'__metadata__' must be an object of strings, got " + d::dump_short(entry));
      }
      for (const auto& [mk, mv] : entry.items()) {
        if (!mv.is_string()) {
          throw FormatError::at_offset(
              name, d::key_offset(header, mk),
              "'__metadata__' value of " + quote(mk) + " must be a string, got " + d::dump_short(mv));
        }
        out.metadata[mk] = mv.get<std::string>();
      }
      continue;
    }
    const std::string where = "tensor " + quote(key) + ": ";
    if (key.empty()) throw FormatError::at_offset(name, at, "empty tensor name");
    if (!entry.is_object())
      throw FormatError::at_offset(name, at, where + "entry must be an object, got " + d::dump_short(entry));
    for (const auto& [field, value] : entry.items()) {
      (void)value;
      if (field != "dtype" && field != "shape" && field != "data_offsets") {
        throw FormatError::at_offset(name, at, where + "unknown field " + quote(field));
      }
    }
    if (!entry.contains("dtype") || !entry.contains("shape") || !entry.contains("data_offsets")) {
      throw FormatError::at_offset(
          name, at, where + "needs 'dtype', 'shape' and 'data_offsets', got " + d::dump_short(entry));
    }
    const auto& jd = entry["dtype"];
    d::DtypeCode dc{};
    if (!jd.is_string() || !d::st_dtype(jd.get<std::string>(), dc)) {
      throw FormatError::at_offset(name, at,
                                   where + "unknown dtype " + d::dump_short(jd) +
                                       " (expected F32 F64 F16 BF16 I64 I32 I16 I8 U8 BOOL)");
    }
    const auto& js = entry["shape"];
    if (!js.is_array())
      throw FormatError::at_offset(name, at, where + "shape must be an array, got " + d::dump_short(js));
    std::vector<int64_t> shape;
    for (const auto& dim : js) {
      if (!dim.is_number_unsigned() ||
          dim.get<uint64_t>() > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
        throw FormatError::at_offset(
            name, at, where + "shape entries must be non-negative integers, got " + d::dump_short(js));
      }
      shape.push_back(static_cast<int64_t>(dim.get<uint64_t>()));
    }
    if (shape.size() > 64)
      throw FormatError::at_offset(name, at, where + "too many dimensions: " + d::dump_short(js));
    const auto& jo = entry["data_offsets"];
    if (!jo.is_array() || jo.size() != 2 || !jo[0].is_number_unsigned() || !jo[1].is_number_unsigned()) {
      throw FormatError::at_offset(
          name, at,
          where + "data_offsets must be [begin, end] non-negative integers, got " + d::dump_short(jo));
    }
    const uint64_t b = jo[0].get<uint64_t>(), e = jo[1].get<uint64_t>();
    if (b > e || e > data_size) {
      throw FormatError::at_offset(name, at,
                                   where + "data_offsets " + d::dump_short(jo) +
                                       " outside the data section of " + std::to_string(data_size) +
                                       " bytes");
    }
    const int64_t numel = d::bounded_numel(shape, data_size / static_cast<uint64_t>(dc.itemsize) + 1);
    if (numel < 0 || static_cast<uint64_t>(numel) * static_cast<uint64_t>(dc.itemsize) != e - b) {
      throw FormatError::at_offset(
          name, at,
          where + "data_offsets " + d::dump_short(jo) + " span " + std::to_string(e - b) +
              " bytes but shape " + d::dump_short(js) + " of " + jd.get<std::string>() + " needs " +
              (numel < 0
                   ? std::string("more")
                   : std::to_string(static_cast<uint64_t>(numel) * static_cast<uint64_t>(dc.itemsize))));
    }
    spans.push_back({b, e, key});
    out.tensors.emplace_back(key, d::tensor_from_bytes(bytes.data() + data_start + b, shape, dc.dtype, false,
                                                       name, static_cast<int64_t>(data_start + b)));
  }
  std::sort(spans.begin(), spans.end(), [](const Span& x, const Span& y) { return x.begin < y.begin; });
  const Span* prev = nullptr;
  for (const auto& s : spans) {
    if (s.begin == s.end) continue;
    if (prev != nullptr && s.begin < prev->end) {
      throw FormatError::at_offset(name, d::key_offset(header, s.name),
                                   "tensor " + quote(s.name) + ": data_offsets [" + std::to_string(s.begin) +
                                       ", " + std::to_string(s.end) + "] overlap tensor " +
                                       quote(prev->name) + " [" + std::to_string(prev->begin) + ", " +
                                       std::to_string(prev->end) + "]");
    }
    prev = &s;
  }
  return out;
}

SafetensorsFile read_safetensors(const std::string& path) {
  return parse_safetensors(read_file_bytes(path), path);
}

std::string encode_safetensors(const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                               const std::map<std::string, std::string>& metadata) {
  namespace d = tensor_io_detail;
  d::OrderedJson header = d::OrderedJson::object();
  if (!metadata.empty()) {
    d::OrderedJson m = d::OrderedJson::object();
    for (const auto& [k, v] : metadata) m[k] = v;
    header["__metadata__"] = m;
  }
  std::set<std::string> seen;
  std::vector<torch::Tensor> contiguous;
  uint64_t offset = 0;
  for (const auto& [n, t] : tensors) {
    if (n.empty() || n == "__metadata__")
      throw std::invalid_argument("encode_safetensors: invalid tensor name " + quote(n));
    if (!seen.insert(n).second)
      throw std::invalid_argument("encode_safetensors: duplicate tensor name " + quote(n));
    TORCH_CHECK(t.defined(), "encode_safetensors: tensor '", n, "' is undefined");
    const std::string code = d::st_code(t.scalar_type());
    torch::Tensor c = t.detach().cpu().contiguous();
    const uint64_t nbytes = static_cast<uint64_t>(c.numel()) * static_cast<uint64_t>(c.element_size());
    d::OrderedJson e = d::OrderedJson::object();
    e["dtype"] = code;
    e["shape"] = c.sizes().vec();
    e["data_offsets"] = {offset, offset + nbytes};
    header[n] = e;
    offset += nbytes;
    contiguous.push_back(c);
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  std::string out;
  out.reserve(8 + text.size() + offset);
  d::store_le(out, text.size(), 8);
  out += text;
  for (const auto& c : contiguous) {
    const size_t nbytes = static_cast<size_t>(c.numel()) * static_cast<size_t>(c.element_size());
    if (nbytes > 0) out.append(static_cast<const char*>(c.data_ptr()), nbytes);
  }
  return out;
}

void write_safetensors(const std::string& path,
                       const std::vector<std::pair<std::string, torch::Tensor>>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  write_file_bytes(path, encode_safetensors(tensors, metadata));
}

}  // namespace phonemenet
