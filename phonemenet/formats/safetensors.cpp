// safetensors codec: a strict reader (offsets, overlaps, dtypes, metadata) and a writer.
#include "phonemenet/formats/safetensors.h"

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

// ====================================================================== safetensors

const torch::Tensor* SafetensorsFile::find(const std::string& name) const {
  for (const auto& [n, t] : tensors) {
    if (n == name) return &t;
  }
  return nullptr;
}

namespace tensor_io_detail {

/// The header of a safetensors file: the 8-byte length, then a JSON object without duplicate keys
/// at any depth (JSON parsers silently keep one of them).
struct StHeader {
  std::string text;  // the JSON text (file offset 8)
  OrderedJson json;
  uint64_t data_start = 0, data_size = 0;
};

StHeader parse_st_header(const std::string& bytes, const std::string& name) {
  if (bytes.size() < 8) {
    throw FormatError::at_offset(
        name, 0,
        "file has " + std::to_string(bytes.size()) + " bytes, too short for the 8-byte header length");
  }
  const uint64_t n = load_le(bytes, 0, 8);
  if (n > bytes.size() - 8) {
    throw FormatError::at_offset(
        name, 0,
        "header length " + std::to_string(n) + " is beyond the file size " + std::to_string(bytes.size()));
  }
  StHeader h;
  h.text = bytes.substr(8, n);
  h.data_start = 8 + n;
  h.data_size = bytes.size() - h.data_start;
  const std::string& header = h.text;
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
        const int64_t at = key_offset(header, k, first == std::string::npos ? 0 : first + 1);
        throw FormatError::at_offset(name, at, "duplicate JSON key " + quote(k) + " in header");
      }
    }
    return true;
  };
  try {
    h.json = OrderedJson::parse(header, cb);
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
  if (!h.json.is_object()) {
    throw FormatError::at_offset(
        name, 8,
        std::string("header must be a JSON object, got ") + h.json.type_name() + " " + dump_short(h.json));
  }
  return h;
}

/// `__metadata__`: an object of strings.
void read_st_metadata(const OrderedJson& entry, const StHeader& h, const std::string& name,
                      std::map<std::string, std::string>& out) {
  if (!entry.is_object()) {
    throw FormatError::at_offset(name, key_offset(h.text, "__metadata__"),
                                 "'__metadata__' must be an object of strings, got " + dump_short(entry));
  }
  for (const auto& [mk, mv] : entry.items()) {
    if (!mv.is_string()) {
      throw FormatError::at_offset(
          name, key_offset(h.text, mk),
          "'__metadata__' value of " + quote(mk) + " must be a string, got " + dump_short(mv));
    }
    out[mk] = mv.get<std::string>();
  }
}

/// One tensor's entry, checked: dtype, shape and byte span inside the data section.
struct StEntry {
  DtypeCode dtype{};
  std::vector<int64_t> shape;
  uint64_t begin = 0, end = 0;
};

StEntry read_st_entry(const std::string& key, const OrderedJson& entry, const StHeader& h,
                      const std::string& name) {
  const int64_t at = key_offset(h.text, key);
  const std::string where = "tensor " + quote(key) + ": ";
  if (key.empty()) throw FormatError::at_offset(name, at, "empty tensor name");
  if (!entry.is_object())
    throw FormatError::at_offset(name, at, where + "entry must be an object, got " + dump_short(entry));
  for (const auto& [field, value] : entry.items()) {
    (void)value;
    if (field != "dtype" && field != "shape" && field != "data_offsets") {
      throw FormatError::at_offset(name, at, where + "unknown field " + quote(field));
    }
  }
  if (!entry.contains("dtype") || !entry.contains("shape") || !entry.contains("data_offsets")) {
    throw FormatError::at_offset(
        name, at, where + "needs 'dtype', 'shape' and 'data_offsets', got " + dump_short(entry));
  }
  StEntry out;
  const auto& jd = entry["dtype"];
  if (!jd.is_string() || !st_dtype(jd.get<std::string>(), out.dtype)) {
    throw FormatError::at_offset(
        name, at,
        where + "unknown dtype " + dump_short(jd) + " (expected F32 F64 F16 BF16 I64 I32 I16 I8 U8 BOOL)");
  }
  const auto& js = entry["shape"];
  if (!js.is_array())
    throw FormatError::at_offset(name, at, where + "shape must be an array, got " + dump_short(js));
  for (const auto& dim : js) {
    if (!dim.is_number_unsigned() ||
        dim.get<uint64_t>() > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
      throw FormatError::at_offset(
          name, at, where + "shape entries must be non-negative integers, got " + dump_short(js));
    }
    out.shape.push_back(static_cast<int64_t>(dim.get<uint64_t>()));
  }
  if (out.shape.size() > 64)
    throw FormatError::at_offset(name, at, where + "too many dimensions: " + dump_short(js));
  if (!empty_shape_fits(out.shape, out.dtype.itemsize))
    throw FormatError::at_offset(
        name, at,
        where + "shape " + dump_short(js) +
            " is empty, but its other dimensions multiply past 2^63 bytes (no array can have "
            "that shape)");
  const auto& jo = entry["data_offsets"];
  if (!jo.is_array() || jo.size() != 2 || !jo[0].is_number_unsigned() || !jo[1].is_number_unsigned()) {
    throw FormatError::at_offset(
        name, at, where + "data_offsets must be [begin, end] non-negative integers, got " + dump_short(jo));
  }
  out.begin = jo[0].get<uint64_t>();
  out.end = jo[1].get<uint64_t>();
  if (out.begin > out.end || out.end > h.data_size) {
    throw FormatError::at_offset(name, at,
                                 where + "data_offsets " + dump_short(jo) + " outside the data section of " +
                                     std::to_string(h.data_size) + " bytes");
  }
  const auto item = static_cast<uint64_t>(out.dtype.itemsize);
  const int64_t numel = bounded_numel(out.shape, h.data_size / item + 1);
  if (numel < 0 || static_cast<uint64_t>(numel) * item != out.end - out.begin) {
    throw FormatError::at_offset(
        name, at,
        where + "data_offsets " + dump_short(jo) + " span " + std::to_string(out.end - out.begin) +
            " bytes but shape " + dump_short(js) + " of " + jd.get<std::string>() + " needs " +
            (numel < 0 ? std::string("more") : std::to_string(static_cast<uint64_t>(numel) * item)));
  }
  return out;
}

/// No two non-empty tensors share bytes.
struct StSpan {
  uint64_t begin, end;
  std::string name;
};
void check_st_overlaps(std::vector<StSpan> spans, const StHeader& h, const std::string& name) {
  std::sort(spans.begin(), spans.end(), [](const StSpan& x, const StSpan& y) { return x.begin < y.begin; });
  const StSpan* prev = nullptr;
  for (const auto& s : spans) {
    if (s.begin == s.end) continue;
    if (prev != nullptr && s.begin < prev->end) {
      throw FormatError::at_offset(name, key_offset(h.text, s.name),
                                   "tensor " + quote(s.name) + ": data_offsets [" + std::to_string(s.begin) +
                                       ", " + std::to_string(s.end) + "] overlap tensor " +
                                       quote(prev->name) + " [" + std::to_string(prev->begin) + ", " +
                                       std::to_string(prev->end) + "]");
    }
    prev = &s;
  }
}

}  // namespace tensor_io_detail

SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& name) {
  namespace d = tensor_io_detail;
  const d::StHeader h = d::parse_st_header(bytes, name);
  std::vector<d::StSpan> spans;
  SafetensorsFile out;
  for (const auto& [key, entry] : h.json.items()) {
    if (key == "__metadata__") {
      d::read_st_metadata(entry, h, name, out.metadata);
      continue;
    }
    const d::StEntry e = d::read_st_entry(key, entry, h, name);
    spans.push_back({e.begin, e.end, key});
    out.tensors.emplace_back(
        key, d::tensor_from_bytes(bytes.data() + h.data_start + e.begin, e.shape, e.dtype.dtype, false, name,
                                  static_cast<int64_t>(h.data_start + e.begin)));
  }
  d::check_st_overlaps(std::move(spans), h, name);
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
