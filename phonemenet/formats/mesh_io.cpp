// Mesh codecs. OBJ and OFF are read by small strict parsers of our own (line numbers in
// errors, vertices kept in file order, texture coordinates/normals never split vertices;
// OpenMesh's stream readers do not report malformed numbers). PLY is read by OpenMesh's
// reader into a recording importer that stores vertices and
// faces exactly as the reader delivers them (no half-edge connectivity, so non-manifold
// input is neither reordered nor duplicated). OBJ and binary PLY are written by hand.
#include <OpenMesh/Core/IO/IOManager.hh>
#include <OpenMesh/Core/IO/Options.hh>
#include <OpenMesh/Core/IO/importer/BaseImporter.hh>
#include <OpenMesh/Core/System/omstream.hh>
#include <torch/types.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <vector>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/mesh.h"

namespace phonemenet {
namespace mesh_io_detail {

std::string extension_of(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  if (!ext.empty() && ext[0] == '.') ext = ext.substr(1);
  return to_lower(ext);
}

struct RawMesh {
  std::vector<float> xyz;                   // 3 per vertex
  std::vector<std::vector<int64_t>> faces;  // 0-based indices
  std::vector<int64_t> face_lines;          // OBJ: line of each face (0 = unknown)
  std::vector<int64_t> vertex_lines;        // OBJ: line of each vertex (0 = unknown)
  bool one_based = false;                   // OBJ: report indices 1-based
};

// ------------------------------------------------------------------ OBJ

bool parse_float(const char* b, const char* e, float& out) {
  if (b < e && *b == '+') ++b;
  if (b >= e) return false;
  auto r = std::from_chars(b, e, out);
  return r.ec == std::errc() && r.ptr == e;
}

bool parse_int(const char* b, const char* e, int64_t& out) {
  if (b < e && *b == '+') ++b;
  if (b >= e) return false;
  auto r = std::from_chars(b, e, out);
  return r.ec == std::errc() && r.ptr == e;
}

RawMesh parse_obj(const std::string& bytes, const std::string& name) {
  RawMesh m;
  m.one_based = true;
  size_t pos = 0;
  int64_t line_no = 0;
  std::vector<std::pair<const char*, const char*>> tok;
  while (pos < bytes.size()) {
    size_t end = bytes.find('\n', pos);
    if (end == std::string::npos) end = bytes.size();
    ++line_no;
    const char* b = bytes.data() + pos;
    const char* e = bytes.data() + end;
    pos = end + 1;
    if (e > b && e[-1] == '\r') --e;
    tok.clear();
    for (const char* p = b; p < e;) {
      while (p < e && (*p == ' ' || *p == '\t')) ++p;
      if (p >= e || *p == '#') break;
      const char* s = p;
      while (p < e && *p != ' ' && *p != '\t') ++p;
      tok.emplace_back(s, p);
    }
    if (tok.empty()) continue;
    const std::string key(tok[0].first, tok[0].second);
    const std::string line_text(b, e);
    if (key == "v") {
      if (tok.size() != 4 && tok.size() != 5 && tok.size() != 7) {
        throw FormatError(name, line_no,
                          "vertex needs 3 coordinates (optionally w or r g b), got " + quote(line_text));
      }
      const int64_t vi = static_cast<int64_t>(m.xyz.size() / 3);
      for (size_t k = 1; k < tok.size(); ++k) {
        float v = 0;
        if (!parse_float(tok[k].first, tok[k].second, v)) {
          throw FormatError(name, line_no,
                            "vertex " + std::to_string(vi) + ": expected a number, got " +
                                quote(std::string(tok[k].first, tok[k].second)));
        }
        if (k <= 3) {
          if (!std::isfinite(v)) {
            throw FormatError(name, line_no,
                              "vertex " + std::to_string(vi) + " has a non-finite coordinate " +
                                  quote(std::string(tok[k].first, tok[k].second)));
          }
          m.xyz.push_back(v);
        }
      }
      m.vertex_lines.push_back(line_no);
    } else if (key == "f") {
      if (tok.size() < 4)
        throw FormatError(name, line_no, "face needs at least 3 vertices, got " + quote(line_text));
      std::vector<int64_t> face;
      const int64_t defined = static_cast<int64_t>(m.xyz.size() / 3);
      for (size_t k = 1; k < tok.size(); ++k) {
        const char* s = tok[k].first;
        const char* slash = std::find(s, tok[k].second, '/');
        int64_t idx = 0;
        if (!parse_int(s, slash, idx) || idx == 0) {
          throw FormatError(name, line_no,
                            "face: expected a vertex index (1-based, or negative), got " +
                                quote(std::string(s, tok[k].second)));
        }
        if (idx < 0) {
          if (-idx > defined) {
            throw FormatError(name, line_no,
                              "face: relative vertex index " + quote(std::string(s, slash)) +
                                  " points before the first vertex (" + std::to_string(defined) +
                                  " defined so far)");
          }
          idx = defined + idx;
        } else {
          idx -= 1;
        }
        face.push_back(idx);
      }
      m.faces.push_back(std::move(face));
      m.face_lines.push_back(line_no);
    } else if (key == "vt" || key == "vn" || key == "vp" || key == "g" || key == "o" || key == "s" ||
               key == "usemtl" || key == "mtllib" || key == "l" || key == "p") {
      // Texture coordinates, normals, groups, smoothing, materials, lines and points: not geometry we keep.
    } else {
      throw FormatError(name, line_no, "unsupported OBJ statement " + quote(key));
    }
  }
  return m;
}

// ------------------------------------------------------------------ OFF

// Splits a line (comments after '#' dropped) into whitespace-separated tokens.
void tokenize(const char* b, const char* e, std::vector<std::pair<const char*, const char*>>& tok) {
  tok.clear();
  for (const char* p = b; p < e;) {
    while (p < e && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
    if (p >= e || *p == '#') break;
    const char* s = p;
    while (p < e && *p != ' ' && *p != '\t' && *p != '\r') ++p;
    tok.emplace_back(s, p);
  }
}

// OFF (ASCII): "OFF" (or COFF/NOFF/CNOFF), "nV nF nE", nV vertex lines "x y z [extra]",
// nF face lines "n i1 ... in [color]". One element per line, so errors carry line numbers.
RawMesh parse_off(const std::string& bytes, const std::string& name) {
  RawMesh m;
  std::vector<std::pair<const char*, const char*>> tok;
  size_t pos = 0;
  int64_t line_no = 0;
  auto next_line = [&]() -> bool {  // next non-empty line into tok
    while (pos < bytes.size()) {
      size_t end = bytes.find('\n', pos);
      if (end == std::string::npos) end = bytes.size();
      ++line_no;
      tokenize(bytes.data() + pos, bytes.data() + end, tok);
      pos = end + 1;
      if (!tok.empty()) return true;
    }
    tok.clear();
    return false;
  };
  auto text = [&](size_t k) { return std::string(tok[k].first, tok[k].second); };
  if (!next_line()) throw FormatError(name, 0, "empty OFF data");
  const std::string magic = text(0);
  if (magic != "OFF" && magic != "COFF" && magic != "NOFF" && magic != "CNOFF") {
    throw FormatError(name, line_no, "expected 'OFF' header, got " + quote(magic));
  }
  size_t first = 1;
  if (tok.size() > 1 && text(1) == "BINARY") throw FormatError(name, line_no, "binary OFF is not supported");
  if (tok.size() == 1) {
    if (!next_line()) throw FormatError(name, line_no, "missing 'nV nF nE' counts");
    first = 0;
  }
  if (tok.size() - first != 3 && tok.size() - first != 2) {
    throw FormatError(
        name, line_no,
        "expected 'nV nF nE' counts, got " + quote(std::string(tok[first].first, tok.back().second)));
  }
  int64_t counts[2] = {0, 0};
  for (size_t k = 0; k < 2; ++k) {
    if (!parse_int(tok[first + k].first, tok[first + k].second, counts[k]) || counts[k] < 0) {
      throw FormatError(name, line_no, "expected a non-negative count, got " + quote(text(first + k)));
    }
  }
  const int64_t nv = counts[0], nf = counts[1];
  // One element per line: counts beyond the number of lines cannot be satisfied.
  const auto lines_left =
      static_cast<int64_t>(std::count(
          bytes.begin() + static_cast<std::ptrdiff_t>(std::min(pos, bytes.size())), bytes.end(), '\n')) +
      1;
  if (nv > lines_left || nf > lines_left || nv + nf > lines_left) {
    throw FormatError(name, line_no,
                      "header declares " + std::to_string(nv) + " vertices and " + std::to_string(nf) +
                          " faces but only " + std::to_string(lines_left) + " lines follow");
  }
  m.xyz.reserve(static_cast<size_t>(3 * nv));
  for (int64_t v = 0; v < nv; ++v) {
    if (!next_line())
      throw FormatError(name, line_no,
                        "file ends after " + std::to_string(v) + " of " + std::to_string(nv) + " vertices");
    if (tok.size() < 3)
      throw FormatError(name, line_no,
                        "vertex " + std::to_string(v) + " needs 3 coordinates, got " + quote(text(0)));
    for (size_t k = 0; k < 3; ++k) {
      float x = 0;
      if (!parse_float(tok[k].first, tok[k].second, x)) {
        throw FormatError(name, line_no,
                          "vertex " + std::to_string(v) + ": expected a number, got " + quote(text(k)));
      }
      if (!std::isfinite(x)) {
        throw FormatError(name, line_no,
                          "vertex " + std::to_string(v) + " has a non-finite coordinate " + quote(text(k)));
      }
      m.xyz.push_back(x);
    }
    m.vertex_lines.push_back(line_no);
  }
  for (int64_t f = 0; f < nf; ++f) {
    if (!next_line())
      throw FormatError(name, line_no,
                        "file ends after " + std::to_string(f) + " of " + std::to_string(nf) + " faces");
    int64_t n = 0;
    if (!parse_int(tok[0].first, tok[0].second, n) || n < 3 || static_cast<size_t>(n) + 1 > tok.size()) {
      throw FormatError(name, line_no,
                        "face " + std::to_string(f) +
                            ": expected a vertex count >= 3 followed by that many indices, got " +
                            quote(text(0)));
    }
    std::vector<int64_t> face(static_cast<size_t>(n));
    for (int64_t k = 0; k < n; ++k) {
      const auto& t = tok[static_cast<size_t>(k) + 1];
      if (!parse_int(t.first, t.second, face[static_cast<size_t>(k)])) {
        throw FormatError(name, line_no,
                          "face " + std::to_string(f) + ": expected a vertex index, got " +
                              quote(std::string(t.first, t.second)));
      }
    }
    m.faces.push_back(std::move(face));
    m.face_lines.push_back(line_no);
  }
  if (next_line()) throw FormatError(name, line_no, "unexpected data after the last face: " + quote(text(0)));
  return m;
}

// ------------------------------------------------------------------ PLY through OpenMesh

// Thrown from the importer to stop OpenMesh when a header promises more elements than
// the bytes can hold (so hostile counts cannot spin the reader).
struct TooManyElements {
  std::string what;
};

class RecordingImporter : public OpenMesh::IO::BaseImporter {
 public:
  RecordingImporter(RawMesh& m, size_t byte_budget) : m_(m), budget_(byte_budget) {}
  using VH = OpenMesh::VertexHandle;
  using FH = OpenMesh::FaceHandle;
  using HH = OpenMesh::HalfedgeHandle;
  using EH = OpenMesh::EdgeHandle;

  VH add_vertex(const OpenMesh::Vec3f& p) override {
    if (n_vertices() + 1 > budget_) throw TooManyElements{"more vertices than the data can hold"};
    m_.xyz.insert(m_.xyz.end(), {p[0], p[1], p[2]});
    return VH(static_cast<int>(n_vertices() - 1));
  }
  VH add_vertex(const OpenMesh::Vec3d& p) override { return add_vertex(OpenMesh::Vec3f(p)); }
  VH add_vertex() override { return add_vertex(OpenMesh::Vec3f(0.f, 0.f, 0.f)); }
  HH add_edge(VH, VH) override { return HH(); }
  FH add_face(const VHandles& idx) override {
    if (m_.faces.size() + 1 > budget_) throw TooManyElements{"more faces than the data can hold"};
    std::vector<int64_t> f;
    f.reserve(idx.size());
    for (const auto& h : idx) f.push_back(h.idx());
    m_.faces.push_back(std::move(f));
    m_.face_lines.push_back(0);
    return FH(static_cast<int>(m_.faces.size() - 1));
  }
  FH add_face(HH) override { return FH(); }
  void add_face_texcoords(FH, VH, const std::vector<OpenMesh::Vec2f>&) override {}
  void add_face_texcoords(FH, VH, const std::vector<OpenMesh::Vec3f>&) override {}
  void set_face_texindex(FH, int) override {}
  void set_point(VH v, const OpenMesh::Vec3f& p) override {
    const auto i = static_cast<size_t>(v.idx());
    if (v.idx() >= 0 && i < n_vertices()) std::copy(p.data(), p.data() + 3, m_.xyz.begin() + 3 * i);
  }
  void set_halfedge(VH, HH) override {}
  void set_normal(VH, const OpenMesh::Vec3f&) override {}
  void set_normal(VH, const OpenMesh::Vec3d&) override {}
  void set_color(VH, const OpenMesh::Vec3uc&) override {}
  void set_color(VH, const OpenMesh::Vec4uc&) override {}
  void set_color(VH, const OpenMesh::Vec3f&) override {}
  void set_color(VH, const OpenMesh::Vec4f&) override {}
  void set_texcoord(VH, const OpenMesh::Vec2f&) override {}
  void set_status(VH, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_next(HH, HH) override {}
  void set_face(HH, FH) override {}
  void request_face_texcoords2D() override {}
  void set_texcoord(HH, const OpenMesh::Vec2f&) override {}
  void set_texcoord(VH, const OpenMesh::Vec3f&) override {}
  void set_texcoord(HH, const OpenMesh::Vec3f&) override {}
  void set_status(HH, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_color(EH, const OpenMesh::Vec3uc&) override {}
  void set_color(EH, const OpenMesh::Vec4uc&) override {}
  void set_color(EH, const OpenMesh::Vec3f&) override {}
  void set_color(EH, const OpenMesh::Vec4f&) override {}
  void set_status(EH, const OpenMesh::Attributes::StatusInfo&) override {}
  void set_normal(FH, const OpenMesh::Vec3f&) override {}
  void set_normal(FH, const OpenMesh::Vec3d&) override {}
  void set_color(FH, const OpenMesh::Vec3uc&) override {}
  void set_color(FH, const OpenMesh::Vec4uc&) override {}
  void set_color(FH, const OpenMesh::Vec3f&) override {}
  void set_color(FH, const OpenMesh::Vec4f&) override {}
  void set_status(FH, const OpenMesh::Attributes::StatusInfo&) override {}
  void add_texture_information(int, std::string) override {}
  void reserve(unsigned int, unsigned int, unsigned int) override {}
  size_t n_vertices() const override { return m_.xyz.size() / 3; }
  size_t n_faces() const override { return m_.faces.size(); }
  size_t n_edges() const override { return 0; }

 private:
  RawMesh& m_;
  size_t budget_;
};

void silence_openmesh() {
  static std::once_flag once;
  std::call_once(once, [] {
    omerr().disable();
    omlog().disable();
    omout().disable();
  });
}

RawMesh parse_with_openmesh(const std::string& bytes, const std::string& ext, const std::string& name) {
  silence_openmesh();
  static std::mutex mutex;  // OpenMesh's IOManager and readers are shared singletons
  std::lock_guard<std::mutex> lock(mutex);
  // Validate the header strictly before OpenMesh sees it (its header parser can loop
  // forever on malformed lines). Declared element counts are also checked against what
  // OpenMesh delivers, since its reader does not report truncated data.
  const size_t header_end = std::min(bytes.find("\nend_header\n"), bytes.find("\nend_header\r\n"));
  if (bytes.compare(0, 4, "ply\n") != 0 || header_end == std::string::npos) {
    throw FormatError(name, 1,
                      "not a PLY file: expected 'ply' ... 'end_header', got " + quote(bytes.substr(0, 40)));
  }
  int64_t declared_v = -1, declared_f = -1, line_no = 1;
  bool binary = false, have_format = false, in_element = false;
  {
    static const std::vector<std::string> kTypes = {"char",  "uchar",  "short",   "ushort", "int",   "uint",
                                                    "float", "double", "int8",    "uint8",  "int16", "uint16",
                                                    "int32", "uint32", "float32", "float64"};
    auto is_type = [](const std::string& t) {
      return std::find(kTypes.begin(), kTypes.end(), t) != kTypes.end();
    };
    std::istringstream hs(bytes.substr(4, header_end - 4 + 1));
    std::string line;
    while (std::getline(hs, line)) {
      ++line_no;
      if (!line.empty() && line.back() == '\r') line.pop_back();
      std::istringstream ls(line);
      std::vector<std::string> w;
      for (std::string t; ls >> t;) w.push_back(t);
      const std::string kw = w.empty() ? std::string() : w[0];
      if (kw == "comment" || kw == "obj_info") continue;
      bool ok = false;
      if (kw == "format") {
        ok = !have_format && w.size() == 3 && w[2] == "1.0" &&
             (w[1] == "ascii" || w[1] == "binary_little_endian" || w[1] == "binary_big_endian");
        binary = ok && w[1] != "ascii";
        have_format = true;
      } else if (kw == "element" && have_format && w.size() == 3) {
        int64_t count = -1;
        if (!parse_int(w[2].data(), w[2].data() + w[2].size(), count) || count < 0 ||
            count > static_cast<int64_t>(bytes.size())) {
          throw FormatError(name, line_no,
                            "element " + quote(w[1]) + ": count " + quote(w[2]) +
                                " is not a non-negative integer the data can hold");
        }
        if (w[1] == "vertex") declared_v = count;
        if (w[1] == "face") declared_f = count;
        ok = in_element = true;
      } else if (kw == "property" && in_element) {
        ok = (w.size() == 3 && is_type(w[1])) ||
             (w.size() == 5 && w[1] == "list" && is_type(w[2]) && is_type(w[3]));
      }
      if (!ok) throw FormatError(name, line_no, "malformed PLY header line " + quote(line));
    }
  }
  if (declared_v < 0) throw FormatError(name, 0, "PLY header declares no 'element vertex'");
  RawMesh m;
  // Every element takes at least 2 bytes in any encoding.
  RecordingImporter importer(m, bytes.size() / 2 + 1);
  std::istringstream in(bytes);
  OpenMesh::IO::Options opt;
  if (binary) opt += OpenMesh::IO::Options::Binary;
  bool ok = false;
  try {
    ok = OpenMesh::IO::IOManager().read(in, ext, importer, opt);
  } catch (const TooManyElements& e) {
    throw FormatError(
        name, 0,
        "the " + ext + " header declares " + e.what + " (" + std::to_string(bytes.size()) + " bytes)");
  }
  if (!ok)
    throw FormatError(
        name, 0, "OpenMesh cannot read this " + ext + " data (header " + quote(bytes.substr(0, 40)) + ")");
  if (in.fail() || static_cast<int64_t>(importer.n_vertices()) != declared_v ||
      static_cast<int64_t>(importer.n_faces()) != std::max<int64_t>(declared_f, 0)) {
    throw FormatError(name, 0,
                      "malformed or truncated PLY data: header declares " + std::to_string(declared_v) +
                          " vertices and " + std::to_string(std::max<int64_t>(declared_f, 0)) +
                          " faces, OpenMesh read " + std::to_string(importer.n_vertices()) + " and " +
                          std::to_string(importer.n_faces()) + (in.fail() ? " before a read failed" : ""));
  }
  for (size_t i = 0; i < m.xyz.size(); ++i) {
    if (!std::isfinite(m.xyz[i])) {
      throw FormatError(
          name, 0,
          "vertex " + std::to_string(i / 3) + " has a non-finite coordinate " + std::to_string(m.xyz[i]));
    }
  }
  return m;
}

// ------------------------------------------------------------------ tensors

Mesh to_mesh(RawMesh& m, const std::string& name, bool triangulate) {
  const auto nv = static_cast<int64_t>(m.xyz.size() / 3);
  if (nv == 0) throw FormatError(name, 0, "mesh has no vertices");
  for (size_t f = 0; f < m.faces.size(); ++f) {
    if (m.faces[f].size() < 3) {
      throw FormatError(name, m.face_lines[f],
                        "face " + std::to_string(f) + " has " + std::to_string(m.faces[f].size()) +
                            " vertices, expected at least 3");
    }
    for (int64_t idx : m.faces[f]) {
      if (idx < 0 || idx >= nv) {
        const bool obj_line = m.one_based;
        throw FormatError(name, m.face_lines[f],
                          "face " + std::to_string(f) + ": vertex index " +
                              std::to_string(obj_line ? idx + 1 : idx) + " out of range (" +
                              std::to_string(nv) + " vertices" + (obj_line ? ", 1-based" : "") + ")");
      }
    }
  }
  Mesh out;
  out.vertices = torch::empty({nv, 3}, torch::kFloat32);
  std::copy(m.xyz.begin(), m.xyz.end(), out.vertices.data_ptr<float>());
  if (triangulate) {
    std::vector<int64_t> tri;
    for (const auto& f : m.faces) {
      for (size_t i = 1; i + 1 < f.size(); ++i) tri.insert(tri.end(), {f[0], f[i], f[i + 1]});
    }
    const auto nt = static_cast<int64_t>(tri.size() / 3);
    out.faces = torch::empty({nt, 3}, torch::kInt64);
    std::copy(tri.begin(), tri.end(), out.faces.data_ptr<int64_t>());
    return out;
  }
  size_t k = 3;
  for (const auto& f : m.faces) k = std::max(k, f.size());
  out.faces = torch::full({static_cast<int64_t>(m.faces.size()), static_cast<int64_t>(k)}, -1, torch::kInt64);
  int64_t* p = out.faces.data_ptr<int64_t>();
  for (size_t f = 0; f < m.faces.size(); ++f) std::copy(m.faces[f].begin(), m.faces[f].end(), p + f * k);
  return out;
}

// Validated CPU copies for the writers.
struct WriteInput {
  torch::Tensor v;  // [V, 3] float32 contiguous
  torch::Tensor f;  // [F, k] int64 contiguous (maybe [0, 3])
};

WriteInput check_write_input(const std::string& path, const torch::Tensor& vertices,
                             const torch::Tensor& faces) {
  if (!vertices.defined() || vertices.dim() != 2 || vertices.size(1) != 3 || !vertices.is_floating_point()) {
    throw DataError(
        path + ": vertices must be a floating [V, 3] tensor, got " +
        (vertices.defined() ? c10::str(vertices.sizes(), " ", vertices.scalar_type()) : "undefined"));
  }
  WriteInput w;
  w.v = vertices.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  const float* pv = w.v.data_ptr<float>();
  for (int64_t i = 0; i < w.v.numel(); ++i) {
    if (!std::isfinite(pv[i])) {
      throw DataError(path + ": vertex " + std::to_string(i / 3) + " has a non-finite coordinate");
    }
  }
  if (!faces.defined() || faces.numel() == 0) {
    w.f = torch::empty({0, 3}, torch::kInt64);
    return w;
  }
  if (faces.dim() != 2 || faces.size(1) < 3 || faces.is_floating_point()) {
    throw DataError(path + ": faces must be an integer [F, k>=3] tensor, got " +
                    c10::str(faces.sizes(), " ", faces.scalar_type()));
  }
  w.f = faces.detach().to(torch::kCPU, torch::kInt64).contiguous();
  const int64_t nv = w.v.size(0), k = w.f.size(1);
  const int64_t* pf = w.f.data_ptr<int64_t>();
  for (int64_t f = 0; f < w.f.size(0); ++f) {
    int64_t count = 0;
    for (int64_t j = 0; j < k; ++j) {
      const int64_t idx = pf[f * k + j];
      if (idx == -1) continue;
      if (idx < 0 || idx >= nv || count != j) {
        throw DataError(path + ": face " + std::to_string(f) + " has vertex index " + std::to_string(idx) +
                        (idx < 0 || idx >= nv ? " out of range (" + std::to_string(nv) + " vertices)"
                                              : " after -1 padding"));
      }
      ++count;
    }
    if (count < 3) throw DataError(path + ": face " + std::to_string(f) + " has fewer than 3 vertices");
  }
  return w;
}

void append_float(std::string& out, float v) {
  char buf[32];
  auto r = std::to_chars(buf, buf + sizeof(buf), v);
  out.append(buf, r.ptr);
}

std::string encode_obj(const WriteInput& w) {
  std::string out = "# phonemenet\n";
  const float* pv = w.v.data_ptr<float>();
  for (int64_t i = 0; i < w.v.size(0); ++i) {
    out += "v ";
    append_float(out, pv[3 * i]);
    out += ' ';
    append_float(out, pv[3 * i + 1]);
    out += ' ';
    append_float(out, pv[3 * i + 2]);
    out += '\n';
  }
  const int64_t k = w.f.size(1);
  const int64_t* pf = w.f.data_ptr<int64_t>();
  for (int64_t f = 0; f < w.f.size(0); ++f) {
    out += 'f';
    for (int64_t j = 0; j < k && pf[f * k + j] >= 0; ++j) out += ' ' + std::to_string(pf[f * k + j] + 1);
    out += '\n';
  }
  return out;
}

template <typename T>
void append_le(std::string& out, T v) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  out.append(b, sizeof(T));
}

std::string encode_ply(const WriteInput& w) {
  const int64_t nv = w.v.size(0), nf = w.f.size(0), k = w.f.size(1);
  std::string out = "ply\nformat binary_little_endian 1.0\ncomment phonemenet\nelement vertex " +
                    std::to_string(nv) + "\nproperty float x\nproperty float y\nproperty float z\n";
  if (nf > 0) out += "element face " + std::to_string(nf) + "\nproperty list uchar int vertex_indices\n";
  out += "end_header\n";
  const float* pv = w.v.data_ptr<float>();
  for (int64_t i = 0; i < 3 * nv; ++i) append_le(out, pv[i]);
  const int64_t* pf = w.f.data_ptr<int64_t>();
  for (int64_t f = 0; f < nf; ++f) {
    int64_t count = 0;
    while (count < k && pf[f * k + count] >= 0) ++count;
    if (count > 255)
      throw DataError("PLY faces hold at most 255 vertices, face " + std::to_string(f) + " has " +
                      std::to_string(count));
    append_le(out, static_cast<uint8_t>(count));
    for (int64_t j = 0; j < count; ++j) append_le(out, static_cast<int32_t>(pf[f * k + j]));
  }
  return out;
}

void write_checked(const std::string& path, const std::string& ext, const WriteInput& w) {
  if (ext == "obj") {
    write_file_bytes(path, encode_obj(w));
  } else if (ext == "ply") {
    write_file_bytes(path, encode_ply(w));
  } else {
    throw DataError(path + ": cannot write mesh format " + quote(ext) + " (expected .obj or .ply)");
  }
}

}  // namespace mesh_io_detail

Mesh parse_mesh(const std::string& bytes, const std::string& ext, const std::string& name, bool triangulate) {
  namespace d = mesh_io_detail;
  const std::string e = to_lower(ext);
  d::RawMesh raw;
  if (e == "obj") {
    raw = d::parse_obj(bytes, name);
  } else if (e == "off") {
    raw = d::parse_off(bytes, name);
  } else if (e == "ply") {
    raw = d::parse_with_openmesh(bytes, e, name);
  } else {
    throw FormatError(name, 0, "unknown mesh format " + quote(ext) + " (expected obj, ply or off)");
  }
  return d::to_mesh(raw, name, triangulate);
}

Mesh read_mesh(const std::string& path, bool triangulate) {
  namespace d = mesh_io_detail;
  const std::string ext = d::extension_of(path);
  if (ext != "obj" && ext != "ply" && ext != "off") {
    throw FormatError(path, 0, "unknown mesh extension " + quote(ext) + " (expected .obj, .ply or .off)");
  }
  return parse_mesh(read_file_bytes(path), ext, path, triangulate);
}

void write_mesh(const std::string& path, const torch::Tensor& vertices, const torch::Tensor& faces) {
  namespace d = mesh_io_detail;
  d::write_checked(path, d::extension_of(path), d::check_write_input(path, vertices, faces));
}

void write_mesh_sequence(const std::string& dir, const torch::Tensor& frames, const torch::Tensor& faces,
                         const std::string& ext) {
  namespace d = mesh_io_detail;
  if (!frames.defined() || frames.dim() != 3 || frames.size(2) != 3) {
    throw DataError(dir + ": frames must be [T, V, 3], got " +
                    (frames.defined() ? c10::str(frames.sizes()) : std::string("undefined")));
  }
  const std::string e = to_lower(ext);
  if (e != "obj" && e != "ply") throw DataError(dir + ": cannot write mesh format " + quote(ext));
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) throw DataError(dir + ": cannot create directory: " + ec.message());
  for (int64_t t = 0; t < frames.size(0); ++t) {
    char file[32];
    std::snprintf(file, sizeof(file), "frame_%05lld.", static_cast<long long>(t));
    const std::string path = (std::filesystem::path(dir) / (file + e)).string();
    d::write_checked(path, e, d::check_write_input(path, frames[t], faces));
  }
}

void check_vertex_count(const Mesh& mesh, int64_t expected, const std::string& name) {
  const int64_t v = mesh.vertices.defined() && mesh.vertices.dim() >= 1 ? mesh.vertices.size(0) : 0;
  if (v != expected) {
    throw DataError(name + ": mesh has " + std::to_string(v) + " vertices, expected " +
                    std::to_string(expected));
  }
}

}  // namespace phonemenet
