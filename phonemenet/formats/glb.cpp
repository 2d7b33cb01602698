// Reading .glb files (see glb.h): chunks, then the JSON checked field by field against the BIN chunk.
#include "phonemenet/formats/glb.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <iterator>
#include <limits>
#include <vector>

#include "phonemenet/core/checked.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {

namespace glb_detail {

using Json = nlohmann::json;

uint32_t read_u32(const std::string& s, size_t at) {
  uint32_t v = 0;
  std::memcpy(&v, s.data() + at, 4);  // little endian hosts only (x86, ARM)
  return v;
}

/// A JSON value for a message: scalars as JSON (cut at 40 characters), containers by kind.
std::string show(const Json& j) {
  if (j.is_object()) return "an object";
  if (j.is_array()) return "an array";
  std::string s = j.dump(-1, ' ', false, Json::error_handler_t::replace);
  if (s.size() > 40) s = s.substr(0, 40) + "...";
  return s;
}

std::string item(const std::string& path, size_t k) {
  return path + "[" + std::to_string(k) + "]";
}

/// A JSON number that is an integer (2 or 2.0) as int64; false for anything else.
bool as_int64(const Json& j, int64_t* out) {
  if (j.is_number_unsigned()) return checked_cast(j.get<uint64_t>(), out);
  if (j.is_number_integer()) {
    *out = j.get<int64_t>();
    return true;
  }
  if (j.is_number_float()) {
    const double d = j.get<double>();
    if (std::isfinite(d) && d == std::floor(d) && std::fabs(d) <= 9007199254740992.0) {  // 2^53
      *out = static_cast<int64_t>(d);
      return true;
    }
  }
  return false;
}

/// Bytes per component of a glTF componentType, 0 for none.
int64_t component_bytes(int64_t type) {
  switch (type) {
    case 5120:  // BYTE
    case 5121:  // UNSIGNED_BYTE
      return 1;
    case 5122:  // SHORT
    case 5123:  // UNSIGNED_SHORT
      return 2;
    case 5125:  // UNSIGNED_INT
    case 5126:  // FLOAT
      return 4;
    default:
      return 0;
  }
}

/// Components of an accessor type, 0 for none.
int64_t components(const std::string& type) {
  static const std::vector<std::pair<std::string, int64_t>> n = {
      {"SCALAR", 1}, {"VEC2", 2}, {"VEC3", 3}, {"VEC4", 4}, {"MAT2", 4}, {"MAT3", 9}, {"MAT4", 16}};
  for (const auto& [name, count] : n)
    if (name == type) return count;
  return 0;
}

/// Bytes of one element: matrix columns start on 4-byte boundaries (glTF 2.0, 3.6.2.4).
int64_t element_bytes(const std::string& type, int64_t comp) {
  if (type == "MAT2" && comp == 1) return 8;
  if (type == "MAT3" && comp == 1) return 12;
  if (type == "MAT3" && comp == 2) return 24;
  return components(type) * comp;
}

/// Reads the JSON of one file with a type check per field; every failure names the file and the path.
class Reader {
 public:
  explicit Reader(const std::string& name) : name_(name) {}

  [[noreturn]] void fail(const std::string& path, const std::string& what) const {
    throw DataError(name_ + ": " + path + ": " + what);
  }

  /// `j` itself, checked to be an object.
  const Json& object(const Json& j, const std::string& path) const {
    if (!j.is_object()) fail(path, "expected an object, got " + show(j));
    return j;
  }
  /// The member `key` of the object `obj`, nullptr when absent.
  static const Json* find(const Json& obj, const char* key) {
    const auto it = obj.find(key);
    return it == obj.end() ? nullptr : &*it;
  }
  /// The array member `key` (an empty array when absent).
  const Json& array(const Json& obj, const char* key, const std::string& path) const {
    static const Json kEmpty = Json::array();
    const Json* j = find(obj, key);
    if (j == nullptr) return kEmpty;
    if (!j->is_array()) fail(path, "expected an array, got " + show(*j));
    return *j;
  }
  /// The object member `key`, nullptr when absent.
  const Json* object_member(const Json& obj, const char* key, const std::string& path) const {
    const Json* j = find(obj, key);
    if (j != nullptr) object(*j, path);
    return j;
  }
  /// A non-negative integer no greater than `max`.
  int64_t count(const Json& j, const std::string& path, int64_t max) const {
    int64_t v = 0;
    if (!as_int64(j, &v) || v < 0) fail(path, "expected a non-negative integer, got " + show(j));
    if (v > max)
      fail(path, std::to_string(v) + " is more than the " + std::to_string(max) + " this reader accepts");
    return v;
  }
  /// The member `key` as a non-negative integer (`fallback` when absent; required when fallback < 0).
  int64_t count_member(const Json& obj, const char* key, const std::string& path, int64_t fallback,
                       int64_t max = std::numeric_limits<int64_t>::max()) const {
    const Json* j = find(obj, key);
    if (j == nullptr) {
      if (fallback < 0) fail(path, "missing (a non-negative integer is required)");
      return fallback;
    }
    return count(*j, path, max);
  }
  /// The member `key` as an index into an array of `size` entries named `what` (required unless
  /// `optional`, then -1 when absent).
  int64_t index_member(const Json& obj, const char* key, const std::string& path, size_t size,
                       const char* what, bool optional = false) const {
    const Json* j = find(obj, key);
    if (j == nullptr) {
      if (optional) return -1;
      fail(path, std::string("missing (the index of one of the ") + what + ")");
    }
    int64_t v = 0;
    if (!as_int64(*j, &v) || v < 0) fail(path, "expected a non-negative integer, got " + show(*j));
    if (static_cast<uint64_t>(v) >= size)
      fail(path,
           std::to_string(v) + " names no entry of " + what + " (the file has " + std::to_string(size) + ")");
    return v;
  }
  /// The member `key` as a string ("" when absent and not required).
  std::string string_member(const Json& obj, const char* key, const std::string& path, bool required) const {
    const Json* j = find(obj, key);
    if (j == nullptr) {
      if (required) fail(path, "missing (a string is required)");
      return "";
    }
    if (!j->is_string()) fail(path, "expected a string, got " + show(*j));
    return j->get<std::string>();
  }

 private:
  const std::string& name_;
};

const char* const kCompressed =
    "which this reader does not decode; re-export without mesh compression (gltfpack: without -c/-cc)";

/// extensionsUsed / extensionsRequired: strings; a required extension the viewer cannot read is refused.
void check_extensions(const Reader& r, const Json& doc) {
  r.array(doc, "extensionsUsed", "extensionsUsed");
  const Json& required = r.array(doc, "extensionsRequired", "extensionsRequired");
  // Extensions three.js (the viewer's page) reads without a decoder set up.
  static const char* const kRead[] = {"KHR_mesh_quantization", "KHR_texture_transform", "KHR_materials_unlit",
                                      "KHR_materials_emissive_strength", "KHR_materials_ior"};
  for (size_t k = 0; k < required.size(); ++k) {
    const std::string path = item("extensionsRequired", k);
    if (!required[k].is_string()) r.fail(path, "expected a string, got " + show(required[k]));
    const std::string e = required[k].get<std::string>();
    if (e == "EXT_meshopt_compression" || e == "KHR_meshopt_compression" || e == "KHR_draco_mesh_compression")
      r.fail(path, "the file requires " + e + ", " + kCompressed);
    if (std::none_of(std::begin(kRead), std::end(kRead), [&](const char* x) { return e == x; }))
      r.fail(path, "the file requires the extension " + quote(e) +
                       ", which this reader does not support; re-export without it");
  }
}

struct ViewFacts {
  int64_t offset = 0, length = 0, stride = 0;  ///< stride 0: tightly packed
};

struct AccessorFacts {
  int64_t count = 0, component_type = 0;
  int64_t view = -1, offset = 0;  ///< view -1: no bufferView (zeros)
  bool sparse = false;
  std::string type;
  const Json* json = nullptr;
};

/// The bytes `count` elements of `element` bytes need from `offset` at `stride` (0: packed), checked.
bool span_end(int64_t offset, int64_t count, int64_t element, int64_t stride, int64_t* end) {
  if (count == 0) return checked_add(offset, int64_t{0}, end);
  int64_t step = 0, last = 0;
  return checked_mul(count - 1, stride > 0 ? stride : element, &step) && checked_add(offset, step, &last) &&
         checked_add(last, element, end);
}

std::vector<ViewFacts> check_buffer_views(const Reader& r, const Json& doc, const GlbChunks& c) {
  const Json& buffers = r.array(doc, "buffers", "buffers");
  const Json& views = r.array(doc, "bufferViews", "bufferViews");
  const auto bin_size = static_cast<int64_t>(c.bin.size());
  // Which buffers hold bytes this reader can read: buffer 0 without a uri is the BIN chunk.
  std::vector<std::string> why_not(buffers.size());
  for (size_t k = 0; k < buffers.size(); ++k) {
    const std::string path = item("buffers", k);
    const Json& b = r.object(buffers[k], path);
    const int64_t length = r.count_member(b, "byteLength", path + ".byteLength", -1);
    const std::string uri = r.string_member(b, "uri", path + ".uri", false);
    bool fallback = false;
    if (const Json* ext = r.object_member(b, "extensions", path + ".extensions")) {
      if (const Json* mo = r.object_member(*ext, "EXT_meshopt_compression",
                                           path + ".extensions.EXT_meshopt_compression")) {
        const Json* f = Reader::find(*mo, "fallback");
        if (f != nullptr && !f->is_boolean())
          r.fail(path + ".extensions.EXT_meshopt_compression.fallback",
                 "expected true or false, got " + show(*f));
        fallback = f != nullptr && f->get<bool>();
      }
    }
    if (fallback)
      why_not[k] = "it is the fallback of EXT_meshopt_compression, with no data";
    else if (!uri.empty())
      why_not[k] = "its data are in " + quote(uri) + ", not in the .glb";
    else if (k != 0)
      why_not[k] = "a .glb holds one BIN chunk, buffer 0";
    else if (length > bin_size)
      r.fail(path + ".byteLength", std::to_string(length) + " bytes, but the BIN chunk has " +
                                       std::to_string(bin_size) + ": the file is cut or corrupt");
  }
  std::vector<ViewFacts> out(views.size());
  for (size_t k = 0; k < views.size(); ++k) {
    const std::string path = item("bufferViews", k);
    const Json& v = r.object(views[k], path);
    const int64_t buffer = r.index_member(v, "buffer", path + ".buffer", buffers.size(), "buffers");
    const int64_t offset = r.count_member(v, "byteOffset", path + ".byteOffset", 0);
    const int64_t length = r.count_member(v, "byteLength", path + ".byteLength", -1);
    const int64_t stride = r.count_member(v, "byteStride", path + ".byteStride", 0, 252);
    bool meshopt = false;
    if (const Json* ext = r.object_member(v, "extensions", path + ".extensions"))
      meshopt =
          r.object_member(*ext, "EXT_meshopt_compression", path + ".extensions.EXT_meshopt_compression") ||
          r.object_member(*ext, "KHR_meshopt_compression", path + ".extensions.KHR_meshopt_compression");
    const std::string& why = why_not[static_cast<size_t>(buffer)];
    int64_t end = 0;
    const bool inside = checked_add(offset, length, &end) && end <= bin_size;
    // With the extension, the plain range is a fallback: fine when its bytes are there, else undecodable.
    if (meshopt && (!why.empty() || !inside))
      r.fail(path, std::string("uses EXT_meshopt_compression, ") + kCompressed);
    if (!why.empty())
      r.fail(path + ".buffer", "buffer " + std::to_string(buffer) + " cannot be read: " + why);
    if (!inside)
      r.fail(path, "bytes " + std::to_string(offset) + ".." +
                       (end >= offset ? std::to_string(end) : std::string("(past 2^63)")) +
                       " run past the BIN chunk (" + std::to_string(bin_size) +
                       " bytes): the file is cut or corrupt");
    out[k] = {offset, length, stride};
  }
  return out;
}

/// One accessor's bytes inside a bufferView (`what` names the range in the message).
void check_range(const Reader& r, const std::string& path, const std::vector<ViewFacts>& views, int64_t view,
                 int64_t offset, int64_t count, int64_t element, bool strided) {
  const ViewFacts& v = views[static_cast<size_t>(view)];
  int64_t end = 0;
  const bool ok = span_end(offset, count, element, strided ? v.stride : 0, &end);
  if (!ok || end > v.length)
    r.fail(path, std::to_string(count) + " element(s) of " + std::to_string(element) + " bytes from byte " +
                     std::to_string(offset) + " need " +
                     (ok ? std::to_string(end) : std::string("more than 2^63")) + " bytes, but bufferViews[" +
                     std::to_string(view) + "] has " + std::to_string(v.length) +
                     ": the file is cut or corrupt");
}

std::vector<AccessorFacts> check_accessors(const Reader& r, const Json& doc,
                                           const std::vector<ViewFacts>& views) {
  const Json& accessors = r.array(doc, "accessors", "accessors");
  std::vector<AccessorFacts> out(accessors.size());
  for (size_t k = 0; k < accessors.size(); ++k) {
    const std::string path = item("accessors", k);
    const Json& a = r.object(accessors[k], path);
    AccessorFacts& f = out[k];
    f.json = &a;
    const Json* ct = Reader::find(a, "componentType");
    if (ct == nullptr) r.fail(path + ".componentType", "missing");
    if (!as_int64(*ct, &f.component_type) || component_bytes(f.component_type) == 0)
      r.fail(path + ".componentType",
             "expected a glTF component type (5120, 5121, 5122, 5123, 5125 or 5126), got " + show(*ct));
    f.type = r.string_member(a, "type", path + ".type", true);
    if (components(f.type) == 0)
      r.fail(path + ".type", "expected SCALAR, VEC2, VEC3, VEC4, MAT2, MAT3 or MAT4, got " + quote(f.type));
    f.count = r.count_member(a, "count", path + ".count", -1);
    int64_t elements = 0;
    if (!checked_mul(f.count, components(f.type), &elements) || elements > kGlbMaxAccessorElements)
      r.fail(path + ".count", std::to_string(f.count) + " " + f.type + " elements are more than the " +
                                  std::to_string(kGlbMaxAccessorElements) + " values this reader accepts");
    const int64_t element = element_bytes(f.type, component_bytes(f.component_type));
    const int64_t view =
        r.index_member(a, "bufferView", path + ".bufferView", views.size(), "bufferViews", true);
    const int64_t offset = r.count_member(a, "byteOffset", path + ".byteOffset", 0);
    if (view >= 0) check_range(r, path, views, view, offset, f.count, element, true);
    f.view = view;
    f.offset = offset;
    // (No bufferView: zeros, bounded by the element count above.)
    for (const char* bound : {"min", "max"}) {
      const Json& b = r.array(a, bound, path + "." + bound);
      for (size_t i = 0; i < b.size(); ++i)
        if (!b[i].is_number()) r.fail(item(path + "." + bound, i), "expected a number, got " + show(b[i]));
    }
    const Json* sparse = r.object_member(a, "sparse", path + ".sparse");
    if (sparse == nullptr) continue;
    f.sparse = true;
    const std::string sp = path + ".sparse";
    const int64_t n = r.count_member(*sparse, "count", sp + ".count", -1, f.count);
    const Json* idx = r.object_member(*sparse, "indices", sp + ".indices");
    const Json* val = r.object_member(*sparse, "values", sp + ".values");
    if (idx == nullptr || val == nullptr) r.fail(sp, "needs indices and values");
    const int64_t iv =
        r.index_member(*idx, "bufferView", sp + ".indices.bufferView", views.size(), "bufferViews");
    const int64_t ioff = r.count_member(*idx, "byteOffset", sp + ".indices.byteOffset", 0);
    int64_t ict = 0;
    const Json* ictj = Reader::find(*idx, "componentType");
    if (ictj == nullptr || !as_int64(*ictj, &ict) || (ict != 5121 && ict != 5123 && ict != 5125))
      r.fail(sp + ".indices.componentType",
             "expected 5121, 5123 or 5125, got " + (ictj ? show(*ictj) : "nothing"));
    check_range(r, sp + ".indices", views, iv, ioff, n, component_bytes(ict), false);
    const int64_t vv =
        r.index_member(*val, "bufferView", sp + ".values.bufferView", views.size(), "bufferViews");
    const int64_t voff = r.count_member(*val, "byteOffset", sp + ".values.byteOffset", 0);
    check_range(r, sp + ".values", views, vv, voff, n, element, false);
  }
  return out;
}

/// The morph target count of each mesh (their accessor indices checked).
std::vector<int64_t> check_meshes(const Reader& r, const Json& doc, size_t accessors) {
  const Json& meshes = r.array(doc, "meshes", "meshes");
  std::vector<int64_t> targets(meshes.size());
  auto check_attributes = [&](const Json& attrs, const std::string& path) {
    r.object(attrs, path);
    for (const auto& [key, value] : attrs.items()) {
      (void)value;
      r.index_member(attrs, key.c_str(), path + "." + key, accessors, "accessors");
    }
  };
  for (size_t m = 0; m < meshes.size(); ++m) {
    const std::string path = item("meshes", m);
    const Json& mesh = r.object(meshes[m], path);
    const Json& prims = r.array(mesh, "primitives", path + ".primitives");
    for (size_t p = 0; p < prims.size(); ++p) {
      const std::string pp = item(path + ".primitives", p);
      const Json& prim = r.object(prims[p], pp);
      if (const Json* attrs = Reader::find(prim, "attributes")) check_attributes(*attrs, pp + ".attributes");
      r.index_member(prim, "indices", pp + ".indices", accessors, "accessors", true);
      const Json& t = r.array(prim, "targets", pp + ".targets");
      for (size_t k = 0; k < t.size(); ++k) check_attributes(t[k], item(pp + ".targets", k));
      targets[m] = std::max<int64_t>(targets[m], static_cast<int64_t>(t.size()));
    }
  }
  return targets;
}

/// A time for a message: the float32 value to 9 significant digits.
std::string show_time(double t) {
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", t);
  return b;
}

struct TimesFacts {
  double first = 0, last = 0;
};

/// The key times of accessor `index` (a sampler's input, `path`), read from the BIN chunk: float32
/// SCALAR, in a bufferView, finite, non-negative and strictly increasing, with a `min`/`max` (when
/// given) that agree with them to float rounding. `total` counts the key times read so far.
TimesFacts check_times(const Reader& r, const std::string& path, size_t index, const AccessorFacts& a,
                       const std::vector<ViewFacts>& views, const std::string& bin, int64_t* total) {
  const std::string acc = item("accessors", index);
  if (a.component_type != 5126 || a.type != "SCALAR")
    r.fail(path, "the key times must be a SCALAR float accessor (glTF 2.0), got " + a.type + " of type " +
                     std::to_string(a.component_type));
  if (a.count > kGlbMaxKeyframes || *total + a.count > kGlbMaxKeyframes)
    r.fail(path, acc + " holds " + std::to_string(a.count) + " key times" +
                     (*total > 0 ? " (" + std::to_string(*total + a.count) + " in all the samplers)" : "") +
                     ", more than the " + std::to_string(kGlbMaxKeyframes) + " this reader accepts");
  *total += a.count;
  if (a.view < 0)
    r.fail(path, acc +
                     " has no bufferView: key times must be stored (an accessor without data is all "
                     "zeros, which do not increase)");
  if (a.sparse) r.fail(path, acc + " is sparse, which this reader does not read for key times; re-export it");
  TimesFacts out;
  if (a.count == 0) return out;
  const ViewFacts& v = views[static_cast<size_t>(a.view)];
  // In range: check_buffer_views and check_range bounded offset + (count - 1) * stride + 4 by the chunk.
  const int64_t base = v.offset + a.offset, step = v.stride > 0 ? v.stride : 4;
  double previous = 0;
  for (int64_t i = 0; i < a.count; ++i) {
    float t = 0;
    std::memcpy(&t, bin.data() + base + i * step, 4);
    const double d = t;
    const auto at = [&] { return acc + " key time [" + std::to_string(i) + "] is " + show_time(d); };
    if (!std::isfinite(d) || d < 0)
      r.fail(path, at() + ": key times must be finite and non-negative seconds");
    if (i > 0 && !(d > previous))
      r.fail(path, at() + ", not after key time [" + std::to_string(i - 1) + "] (" + show_time(previous) +
                       "): key times must increase");
    if (i == 0) out.first = d;
    previous = d;
  }
  out.last = previous;
  // min/max are the reader's duration elsewhere (three.js): they must be the data's, to float rounding.
  for (const char* bound : {"min", "max"}) {
    const Json& b = r.array(*a.json, bound, acc + "." + bound);
    if (b.empty()) continue;
    const double said = b[0].get<double>(), is = bound[1] == 'i' ? out.first : out.last;
    if (!(std::fabs(said - is) <= 1e-6 * std::max(1.0, std::fabs(is))))
      r.fail(path, acc + "." + bound + " says " + show_time(said) + ", but the " +
                       (bound[1] == 'i' ? "first" : "last") + " key time is " + show_time(is));
  }
  return out;
}

}  // namespace glb_detail

GlbChunks parse_glb(const std::string& bytes, const std::string& name) {
  using glb_detail::read_u32;
  if (bytes.size() < 20) throw FormatError::at_offset(name, 0, "too short for a .glb header");
  if (read_u32(bytes, 0) != 0x46546C67u) throw FormatError::at_offset(name, 0, "bad magic (not glTF)");
  if (read_u32(bytes, 4) != 2)
    throw FormatError::at_offset(name, 4, "version " + std::to_string(read_u32(bytes, 4)) + ", expected 2");
  if (read_u32(bytes, 8) != bytes.size()) {
    throw FormatError::at_offset(name, 8,
                                 "length " + std::to_string(read_u32(bytes, 8)) + " but the file has " +
                                     std::to_string(bytes.size()) + " bytes");
  }
  GlbChunks out;
  size_t at = 12;
  int chunk = 0;
  while (at < bytes.size()) {
    size_t data = 0, end = 0;
    if (!checked_add(at, size_t{8}, &data) || data > bytes.size())
      throw FormatError::at_offset(name, static_cast<int64_t>(at), "truncated chunk header");
    const uint32_t len = read_u32(bytes, at), type = read_u32(bytes, at + 4);
    if (!checked_add(data, static_cast<size_t>(len), &end) || end > bytes.size() || len % 4) {
      throw FormatError::at_offset(name, static_cast<int64_t>(at),
                                   "chunk length " + std::to_string(len) + " is bad (" +
                                       std::to_string(bytes.size() - data) +
                                       " bytes follow the chunk header)");
    }
    if (chunk == 0 && type != 0x4E4F534Au)
      throw FormatError::at_offset(name, static_cast<int64_t>(at), "first chunk is not JSON");
    if (chunk == 0) {
      out.json = bytes.substr(data, len);
      while (!out.json.empty() && out.json.back() == ' ') out.json.pop_back();
    } else if (chunk == 1 && type == 0x004E4942u) {
      out.bin = bytes.substr(data, len);
    }
    at = end;
    ++chunk;
  }
  if (chunk == 0) throw FormatError::at_offset(name, 12, "no JSON chunk");
  return out;
}

GlbAnimationInfo inspect_glb_bytes(const std::string& bytes, const std::string& name) {
  using namespace glb_detail;
  GlbChunks c;
  try {
    c = parse_glb(bytes, name);
  } catch (const FormatError& e) {
    throw DataError(std::string(e.what()) + " (not a complete .glb: re-export it)");
  }
  Json doc;
  try {
    doc = Json::parse(c.json);
  } catch (const Json::exception& e) {
    throw DataError(name + ": the JSON chunk is not valid JSON (" + e.what() + ")");
  }
  const Reader r(name);
  if (!doc.is_object()) r.fail("the JSON chunk", "expected an object, got " + show(doc));
  check_extensions(r, doc);
  const std::vector<ViewFacts> views = check_buffer_views(r, doc, c);
  const std::vector<AccessorFacts> accessors = check_accessors(r, doc, views);
  GlbAnimationInfo info;
  const std::vector<int64_t> mesh_targets = check_meshes(r, doc, accessors.size());
  for (const int64_t t : mesh_targets) info.targets = std::max(info.targets, t);
  const Json& nodes = r.array(doc, "nodes", "nodes");
  // Every animation checked (the page loads them all); the first weights channel gives the facts.
  const Json& animations = r.array(doc, "animations", "animations");
  std::vector<TimesFacts> times(accessors.size());
  std::vector<bool> read(accessors.size(), false);
  int64_t keyframes = 0;
  const AccessorFacts* first = nullptr;
  TimesFacts first_times;
  for (size_t a = 0; a < animations.size(); ++a) {
    const std::string path = item("animations", a);
    const Json& an = r.object(animations[a], path);
    const Json& samplers = r.array(an, "samplers", path + ".samplers");
    struct Sampler {
      int64_t input = 0, output = 0, per_key = 1;  ///< per_key: 3 for CUBICSPLINE (in-tangent, value, out)
      std::string interpolation;
    };
    std::vector<Sampler> sampler_facts(samplers.size());
    for (size_t s = 0; s < samplers.size(); ++s) {
      const std::string sp = item(path + ".samplers", s);
      const Json& sampler = r.object(samplers[s], sp);
      Sampler& f = sampler_facts[s];
      f.input = r.index_member(sampler, "input", sp + ".input", accessors.size(), "accessors");
      f.output = r.index_member(sampler, "output", sp + ".output", accessors.size(), "accessors");
      f.interpolation = r.string_member(sampler, "interpolation", sp + ".interpolation", false);
      if (f.interpolation.empty()) f.interpolation = "LINEAR";
      if (f.interpolation == "CUBICSPLINE")
        f.per_key = 3;
      else if (f.interpolation != "LINEAR" && f.interpolation != "STEP")
        r.fail(sp + ".interpolation", "expected LINEAR, STEP or CUBICSPLINE, got " + quote(f.interpolation));
      const auto in = static_cast<size_t>(f.input);
      if (!read[in]) {
        times[in] = check_times(r, sp + ".input", in, accessors[in], views, c.bin, &keyframes);
        read[in] = true;
      }
    }
    const Json& channels = r.array(an, "channels", path + ".channels");
    for (size_t k = 0; k < channels.size(); ++k) {
      const std::string cp = item(path + ".channels", k);
      const Json& ch = r.object(channels[k], cp);
      const int64_t s = r.index_member(ch, "sampler", cp + ".sampler", samplers.size(), "its samplers");
      const Json* target = Reader::find(ch, "target");
      if (target == nullptr) r.fail(cp + ".target", "missing");
      r.object(*target, cp + ".target");
      const int64_t node = r.index_member(*target, "node", cp + ".target.node", nodes.size(), "nodes", true);
      if (r.string_member(*target, "path", cp + ".target.path", true) != "weights" || node < 0)
        continue;  // (a channel without a node animates nothing: glTF 2.0 says to ignore it)
      // The node's mesh: its morph target count is how many weights each key time needs.
      const std::string np = item("nodes", static_cast<size_t>(node));
      const Json& n = r.object(nodes[static_cast<size_t>(node)], np);
      const int64_t mesh = r.index_member(n, "mesh", np + ".mesh", mesh_targets.size(), "meshes", true);
      const int64_t targets = mesh < 0 ? 0 : mesh_targets[static_cast<size_t>(mesh)];
      if (targets == 0)
        r.fail(cp + ".target.node",
               "animates the weights of " + np + ", which has no mesh with morph targets");
      const Sampler& f = sampler_facts[static_cast<size_t>(s)];
      const std::string sp = item(path + ".samplers", static_cast<size_t>(s));
      const AccessorFacts& in = accessors[static_cast<size_t>(f.input)];
      const AccessorFacts& out = accessors[static_cast<size_t>(f.output)];
      if (out.type != "SCALAR")
        r.fail(sp + ".output", "the weights must be a SCALAR accessor (glTF 2.0), got " + out.type);
      int64_t need = 0;
      if (!checked_mul(in.count, targets, &need) || !checked_mul(need, f.per_key, &need) || out.count != need)
        r.fail(sp, "its output (" + item("accessors", static_cast<size_t>(f.output)) + ") holds " +
                       std::to_string(out.count) + " weights, but its input's " + std::to_string(in.count) +
                       " key times x " + std::to_string(targets) + " morph targets" +
                       (f.per_key == 3 ? " x 3 (CUBICSPLINE)" : "") + " need " +
                       (need > 0 || in.count == 0 ? std::to_string(need) : std::string("more")) +
                       ": the file is cut or corrupt");
      if (first == nullptr) {
        first = &in;
        first_times = times[static_cast<size_t>(f.input)];
      }
    }
  }
  if (info.targets == 0)
    throw DataError(name + ": no mesh with morph targets (the viewer animates morph-target weights)");
  if (first == nullptr) throw DataError(name + ": no animation of the morph-target weights");
  info.frames = first->count;
  if (info.frames < 1) throw DataError(name + ": the weights animation has no keyframes");
  // The rate of the key times read (float32 t / fps): to a thousandth (29.97 stays 29.97).
  const double span = first_times.last - first_times.first;
  if (info.frames > 1 && span > 0)
    info.fps = std::round(1000.0 * static_cast<double>(info.frames - 1) / span) / 1000.0;
  if (!std::isfinite(info.fps)) info.fps = 0;  // times too close together for a rate
  return info;
}

}  // namespace phonemenet
