// BlendshapeRig: regions text format, construction from parts, the weights -> deltas GEMM,
// ICT-FaceKit folders and rig manifests. The procedural head is in procedural_rig.cpp.
#include "datasets/rig.h"

#include <torch/torch.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <exception>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"

namespace phonemenet {

namespace rig_detail {

namespace fs = std::filesystem;

constexpr const char* kIctRegionsResource = "datasets/rigs/ict_facekit_regions.txt";
constexpr int64_t kIctVertexCount = 26719;
constexpr int64_t kIctFaceAreaLast = 9408;  // ICT "full face area": vertices 0..9408 inclusive

bool parse_index(const std::string& token, int64_t& out) {
  if (token.empty() || token.size() > 18) return false;
  for (char c : token)
    if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  out = std::stoll(token);
  return true;
}

// Appends the indices of one token ("12" or "3-9") to `out`; false when malformed.
bool parse_index_token(const std::string& token, std::vector<int64_t>& out, int64_t& bad_value) {
  const size_t dash = token.find('-');
  int64_t a = 0, b = 0;
  if (dash == std::string::npos) {
    if (!parse_index(token, a)) return false;
    out.push_back(a);
    bad_value = a;
    return true;
  }
  if (!parse_index(token.substr(0, dash), a) || !parse_index(token.substr(dash + 1), b) || b < a)
    return false;
  for (int64_t i = a; i <= b; ++i) out.push_back(i);
  bad_value = b;
  return true;
}

bool valid_region_name(const std::string& name) {
  if (name.empty()) return false;
  for (char c : name)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '_') return false;
  return true;
}

// Index list of a manifest mask: "0-9408, 9500 9600-9700".
std::vector<int64_t> parse_mask_spec(const std::string& spec, const std::string& where,
                                     int64_t num_vertices) {
  std::string text = spec;
  std::replace(text.begin(), text.end(), ',', ' ');
  std::istringstream ss(text);
  std::vector<int64_t> out;
  std::string token;
  while (ss >> token) {
    int64_t last = 0;
    if (!parse_index_token(token, out, last))
      throw ConfigError(where + ": mask: expected an index or a range a-b, got " + quote(token));
    if (last >= num_vertices)
      throw ConfigError(where + ": mask: index " + quote(token) + " out of range [0, " +
                        std::to_string(num_vertices) + ")");
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  if (out.empty()) throw ConfigError(where + ": mask: no vertices in " + quote(spec));
  return out;
}

torch::Tensor index_tensor(const std::vector<int64_t>& v) {
  return torch::tensor(v, torch::kInt64);
}

void check_finite(const torch::Tensor& t, const std::string& what) {
  if (!torch::isfinite(t).all().item<bool>()) {
    const int64_t first = torch::nonzero(~torch::isfinite(t.reshape({-1}))).flatten()[0].item<int64_t>();
    throw DataError(what + ": non-finite value at element " + std::to_string(first));
  }
}

// Reads meshes in parallel (OBJ files: read_mesh parses them without shared state);
// rethrows the first failure in list order.
std::vector<Mesh> read_meshes_parallel(const std::vector<std::string>& paths) {
  std::vector<Mesh> meshes(paths.size());
  std::vector<std::exception_ptr> errors(paths.size());
  const size_t hw = std::max(1u, std::thread::hardware_concurrency());
  const size_t workers = std::min<size_t>({hw, size_t{8}, paths.size()});
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t i = next++; i < paths.size(); i = next++) {
      try {
        meshes[i] = read_mesh(paths[i]);
      } catch (...) {
        errors[i] = std::current_exception();
      }
    }
  };
  std::vector<std::thread> pool;
  for (size_t w = 1; w < workers; ++w) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  for (auto& e : errors)
    if (e) std::rethrow_exception(e);
  return meshes;
}

void check_same_count(const Mesh& target, const std::string& path, int64_t expected,
                      const std::string& neutral) {
  if (target.vertices.size(0) != expected)
    throw DataError(path + ": " + std::to_string(target.vertices.size(0)) + " vertices but the neutral " +
                    quote(neutral) + " has " + std::to_string(expected));
}

}  // namespace rig_detail

// ---------------------------------------------------------------------------------------------
// Regions text format

RegionMap parse_regions(const std::string& text, const std::string& name, int64_t num_vertices) {
  RegionMap regions;
  std::map<std::string, std::set<int64_t>> seen;
  std::istringstream in(text);
  std::string line;
  int64_t line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    const std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    const size_t colon = t.find(':');
    if (colon == std::string::npos)
      throw FormatError(name, line_no, "expected 'name: indices...', got " + quote(t));
    const std::string region = trim(t.substr(0, colon));
    if (!rig_detail::valid_region_name(region))
      throw FormatError(name, line_no, "bad region name " + quote(region) + " (letters, digits, '_')");
    std::istringstream ss(t.substr(colon + 1));
    std::string token;
    auto& list = regions[region];
    auto& used = seen[region];
    while (ss >> token) {
      std::vector<int64_t> idx;
      int64_t last = 0;
      if (!rig_detail::parse_index_token(token, idx, last))
        throw FormatError(name, line_no,
                          "region " + quote(region) + ": expected an index or a-b, got " + quote(token));
      if (last >= num_vertices)
        throw FormatError(name, line_no,
                          "region " + quote(region) + ": index " + quote(token) + " out of range [0, " +
                              std::to_string(num_vertices) + ")");
      for (int64_t i : idx) {
        if (!used.insert(i).second)
          throw FormatError(name, line_no,
                            "region " + quote(region) + ": index " + std::to_string(i) + " repeated");
        list.push_back(i);
      }
    }
  }
  for (auto& [region, list] : regions) {
    if (list.empty()) throw FormatError(name, 0, "region " + quote(region) + " is empty");
    std::sort(list.begin(), list.end());
  }
  return regions;
}

std::string encode_regions(const RegionMap& regions, const std::string& header) {
  std::ostringstream out;
  if (!header.empty()) {
    std::istringstream h(header);
    std::string line;
    while (std::getline(h, line)) out << (line.empty() ? "#" : "# " + line) << "\n";
  }
  for (const auto& [name, list] : regions) {
    std::vector<int64_t> v = list;
    std::sort(v.begin(), v.end());
    out << name << ":";
    for (size_t i = 0; i < v.size();) {
      size_t j = i;
      while (j + 1 < v.size() && v[j + 1] == v[j] + 1) ++j;
      out << " " << v[i];
      if (j > i) out << "-" << v[j];
      i = j + 1;
    }
    out << "\n";
  }
  return out.str();
}

// ---------------------------------------------------------------------------------------------
// Construction

BlendshapeRig BlendshapeRig::from_parts(std::string name, torch::Tensor neutral, torch::Tensor faces,
                                        torch::Tensor mask, torch::Tensor basis, std::vector<bool> present,
                                        RegionMap regions) {
  TORCH_CHECK(neutral.defined() && neutral.dim() == 2 && neutral.size(1) == 3 && neutral.size(0) > 0,
              "BlendshapeRig: neutral must be [V, 3], got ", neutral.sizes());
  neutral = neutral.to(torch::kFloat32).contiguous();
  const int64_t V = neutral.size(0);
  rig_detail::check_finite(neutral, name + ": neutral");
  if (!faces.defined()) faces = torch::zeros({0, 3}, torch::kInt64);
  TORCH_CHECK(faces.dim() == 2 && faces.scalar_type() == torch::kInt64,
              "BlendshapeRig: faces must be [F, k] int64");
  if (faces.numel() > 0) {
    TORCH_CHECK(faces.max().item<int64_t>() < V && faces.min().item<int64_t>() >= -1,
                "BlendshapeRig: face index out of range [0, ", V, ")");
  }
  TORCH_CHECK(mask.defined() && mask.dim() == 1 && mask.scalar_type() == torch::kInt64 && mask.numel() > 0,
              "BlendshapeRig: mask must be a non-empty [Vm] int64 tensor");
  mask = mask.contiguous();
  {
    auto m = mask.accessor<int64_t, 1>();
    for (int64_t i = 0; i < m.size(0); ++i) {
      TORCH_CHECK(m[i] >= 0 && m[i] < V, "BlendshapeRig: mask index ", m[i], " out of range [0, ", V, ")");
      TORCH_CHECK(i == 0 || m[i] > m[i - 1], "BlendshapeRig: mask must be strictly ascending");
    }
  }
  const int64_t Vm = mask.size(0);
  TORCH_CHECK(basis.defined() && basis.dim() == 2 && basis.size(0) == kArkitCount && basis.size(1) == Vm * 3,
              "BlendshapeRig: basis must be [52, ", Vm * 3, "], got ", basis.sizes());
  basis = basis.to(torch::kFloat32).contiguous();
  rig_detail::check_finite(basis, name + ": basis");
  TORCH_CHECK(present.size() == static_cast<size_t>(kArkitCount),
              "BlendshapeRig: present must have 52 flags");
  for (int i = 0; i < kArkitCount; ++i)
    TORCH_CHECK(present[i] || basis[i].abs().max().item<float>() == 0.0f, "BlendshapeRig: absent shape ",
                arkit_names()[i], " has a non-zero basis row");
  for (auto& [region, list] : regions) {
    TORCH_CHECK(!list.empty(), "BlendshapeRig: region ", region, " is empty");
    std::sort(list.begin(), list.end());
    TORCH_CHECK(list.front() >= 0 && list.back() < V, "BlendshapeRig: region ", region,
                " index out of range");
    TORCH_CHECK(std::adjacent_find(list.begin(), list.end()) == list.end(), "BlendshapeRig: region ", region,
                " repeats an index");
  }
  BlendshapeRig rig;
  rig.name_ = std::move(name);
  rig.neutral_ = neutral;
  rig.faces_ = faces.contiguous();
  rig.mask_ = mask;
  rig.basis_ = basis;
  rig.present_ = std::move(present);
  rig.regions_ = std::move(regions);
  return rig;
}

BlendshapeRig BlendshapeRig::load(const std::string& spec) {
  namespace fs = std::filesystem;
  if (spec == "procedural") return procedural();
  std::error_code ec;
  if (fs::is_directory(spec, ec)) {
    if (fs::exists(fs::path(spec) / "generic_neutral_mesh.obj")) return from_ict_folder(spec);
    for (const char* m : {"rig.yaml", "rig.yml"})
      if (fs::exists(fs::path(spec) / m)) return from_manifest((fs::path(spec) / m).string());
    throw DataError(spec + ": not a rig folder (expected generic_neutral_mesh.obj or rig.yaml inside)");
  }
  const std::string ext = fs::path(spec).extension().string();
  if (ext == ".yaml" || ext == ".yml") {
    if (!fs::is_regular_file(spec, ec)) throw DataError(spec + ": rig manifest not found");
    return from_manifest(spec);
  }
  throw DataError(
      "rig " + quote(spec) +
      ": expected 'procedural', an ICT-FaceKit folder, a folder with rig.yaml, or a manifest .yaml");
}

BlendshapeRig BlendshapeRig::from_ict_folder(const std::string& dir) {
  namespace fs = std::filesystem;
  const fs::path root(dir);
  const std::string neutral_path = (root / "generic_neutral_mesh.obj").string();
  if (!fs::is_regular_file(neutral_path))
    throw DataError(dir + ": ICT-FaceKit neutral " + quote(neutral_path) + " not found");

  // Files per ARKit shape: "<underscore name>.obj", or the "_L"/"_R" halves when the rig splits it.
  std::vector<std::string> paths = {neutral_path};
  std::vector<std::vector<size_t>> files_of(kArkitCount);
  for (int i = 0; i < kArkitCount; ++i) {
    // "jawLeft.obj" / "mouthLeft.obj" keep the camelCase name; the others use _L/_R.
    const std::string base = arkit_underscore_name(i);
    bool found = false;
    for (const std::string& n : {arkit_names()[i], base}) {
      const fs::path whole = root / (n + ".obj");
      if (!found && fs::is_regular_file(whole)) {
        files_of[i].push_back(paths.size());
        paths.push_back(whole.string());
        found = true;
      }
    }
    if (found) continue;
    const fs::path left = root / (base + "_L.obj"), right = root / (base + "_R.obj");
    if (fs::is_regular_file(left) && fs::is_regular_file(right)) {
      files_of[i].push_back(paths.size());
      paths.push_back(left.string());
      files_of[i].push_back(paths.size());
      paths.push_back(right.string());
    }
  }
  std::vector<Mesh> meshes = rig_detail::read_meshes_parallel(paths);
  const Mesh& neutral = meshes[0];
  const int64_t V = neutral.vertices.size(0);
  if (V <= rig_detail::kIctFaceAreaLast)
    throw DataError(neutral_path + ": " + std::to_string(V) + " vertices; an ICT-FaceKit head has " +
                    std::to_string(rig_detail::kIctVertexCount));
  rig_detail::check_finite(neutral.vertices, neutral_path);
  torch::Tensor mask = torch::arange(rig_detail::kIctFaceAreaLast + 1, torch::kInt64);
  const int64_t Vm = mask.size(0);
  torch::Tensor basis = torch::zeros({kArkitCount, Vm * 3}, torch::kFloat32);
  std::vector<bool> present(kArkitCount, false);
  const torch::Tensor neutral_masked = neutral.vertices.index_select(0, mask);
  for (int i = 0; i < kArkitCount; ++i) {
    for (size_t k : files_of[i]) {
      rig_detail::check_same_count(meshes[k], paths[k], V, neutral_path);
      rig_detail::check_finite(meshes[k].vertices, paths[k]);
      basis[i] += (meshes[k].vertices.index_select(0, mask) - neutral_masked).reshape({-1});
      present[i] = true;
    }
  }
  RegionMap regions;
  if (has_resource(rig_detail::kIctRegionsResource)) {
    regions = parse_regions(std::string(resource(rig_detail::kIctRegionsResource)),
                            rig_detail::kIctRegionsResource, V);
  }
  BlendshapeRig rig =
      from_parts("ict_facekit", neutral.vertices, neutral.faces, mask, basis, present, std::move(regions));
  rig.set_units("cm");
  return rig;
}

BlendshapeRig BlendshapeRig::from_manifest(const std::string& yaml_path) {
  namespace fs = std::filesystem;
  const ConfigSource src = load_config_file(yaml_path);
  ConfigReader root(src);
  const fs::path base = fs::path(yaml_path).parent_path();
  auto resolve = [&](const std::string& p) { return fs::path(p).is_absolute() ? p : (base / p).string(); };
  auto where = [&](const std::string& key) { return src.locate(key).str() + ": " + key; };
  auto require_file = [&](const std::string& key, const std::string& p) {
    const std::string full = resolve(p);
    if (!fs::is_regular_file(full)) throw DataError(where(key) + ": file " + quote(full) + " not found");
    return full;
  };

  const std::string name = root.get<std::string>("name", fs::path(yaml_path).stem().string());
  const std::string neutral_path = require_file("neutral", root.required<std::string>("neutral"));
  const Mesh neutral = read_mesh(neutral_path);
  const int64_t V = neutral.vertices.size(0);
  rig_detail::check_finite(neutral.vertices, neutral_path);

  // Targets: canonical names only (unknown / misspelt keys are rejected by finish()).
  ConfigReader targets = root.section("targets");
  std::vector<std::vector<std::string>> files_of(kArkitCount);
  const YAML::Node tnode = src.root["targets"];
  for (int i = 0; i < kArkitCount; ++i) {
    const std::string& shape = arkit_names()[i];
    if (!targets.has(shape)) {
      targets.ignore(shape);  // known, so misspellings get a did-you-mean
      continue;
    }
    std::vector<std::string> list;
    if (tnode[shape].IsSequence())
      list = targets.required<std::vector<std::string>>(shape);
    else
      list = {targets.required<std::string>(shape)};
    if (list.empty()) targets.fail(shape, "empty list of target files");
    for (const auto& p : list) files_of[i].push_back(require_file("targets." + shape, p));
  }
  targets.finish();

  std::vector<int64_t> mask_list;
  if (auto m = root.optional<std::string>("mask")) {
    mask_list = rig_detail::parse_mask_spec(*m, where("mask"), V);
  } else {
    mask_list.resize(V);
    for (int64_t v = 0; v < V; ++v) mask_list[v] = v;
  }
  const std::optional<std::string> regions_file = root.optional<std::string>("regions");
  const std::string units = root.get<std::string>("units", "");
  if (units != "" && units != "mm" && units != "cm" && units != "m")
    root.fail("units", "unknown unit " + quote(units) + " (expected mm, cm or m)");
  root.finish();

  const torch::Tensor mask = rig_detail::index_tensor(mask_list);
  const int64_t Vm = mask.size(0);
  torch::Tensor basis = torch::zeros({kArkitCount, Vm * 3}, torch::kFloat32);
  std::vector<bool> present(kArkitCount, false);
  const torch::Tensor neutral_masked = neutral.vertices.index_select(0, mask);
  for (int i = 0; i < kArkitCount; ++i) {
    for (const auto& path : files_of[i]) {
      torch::Tensor delta;
      if (fs::path(path).extension() == ".npy") {
        torch::Tensor d = read_npy(path);
        if (d.dim() != 2 || d.size(1) != 3 || (d.size(0) != V && d.size(0) != Vm))
          throw DataError(path + ": delta field must be [V, 3] or [Vm, 3] (V = " + std::to_string(V) +
                          ", Vm = " + std::to_string(Vm) + "), got " + c10::str(d.sizes()));
        if (d.scalar_type() != torch::kFloat32 && d.scalar_type() != torch::kFloat64)
          throw DataError(path + ": delta field must be float32 or float64");
        d = d.to(torch::kFloat32);
        rig_detail::check_finite(d, path);
        delta = d.size(0) == V ? d.index_select(0, mask) : d;
      } else {
        const Mesh target = read_mesh(path);
        rig_detail::check_same_count(target, path, V, neutral_path);
        rig_detail::check_finite(target.vertices, path);
        delta = target.vertices.index_select(0, mask) - neutral_masked;
      }
      basis[i] += delta.reshape({-1});
      present[i] = true;
    }
  }
  RegionMap regions;
  if (regions_file) {
    const std::string rpath = require_file("regions", *regions_file);
    regions = parse_regions(read_file_bytes(rpath), rpath, V);
  }
  BlendshapeRig rig =
      from_parts(name, neutral.vertices, neutral.faces, mask, basis, present, std::move(regions));
  rig.set_units(units);
  return rig;
}

double BlendshapeRig::mm_per_unit() const {
  if (units_ == "mm") return 1.0;
  if (units_ == "cm") return 10.0;
  if (units_ == "m") return 1000.0;
  return 0.0;
}

void BlendshapeRig::set_units(const std::string& units) {
  if (units != "" && units != "mm" && units != "cm" && units != "m")
    throw DataError("rig " + quote(name_) + ": unknown length unit " + quote(units) +
                    " (expected mm, cm or m)");
  units_ = units;
}

// ---------------------------------------------------------------------------------------------
// Evaluation

torch::Tensor BlendshapeRig::masked_neutral() const {
  return neutral_.index_select(0, mask_).reshape({-1});
}

torch::Tensor BlendshapeRig::deltas(const torch::Tensor& weights) const {
  TORCH_CHECK(weights.dim() == 2 && weights.size(1) == kArkitCount,
              "BlendshapeRig::deltas: weights must be [T, 52], got ", weights.sizes());
  return torch::mm(weights.to(basis_.device(), torch::kFloat32), basis_);
}

torch::Tensor BlendshapeRig::apply_deltas(const torch::Tensor& deltas) const {
  const int64_t Vm = num_masked_vertices();
  TORCH_CHECK(deltas.dim() == 2 && deltas.size(1) == Vm * 3,
              "BlendshapeRig::apply_deltas: deltas must be [T, ", Vm * 3, "], got ", deltas.sizes());
  const int64_t T = deltas.size(0);
  torch::Tensor out = neutral_.unsqueeze(0).expand({T, num_vertices(), 3}).clone();
  const torch::Tensor moved =
      deltas.to(torch::kFloat32).reshape({T, Vm, 3}) + neutral_.index_select(0, mask_);
  out.index_copy_(1, mask_, moved);
  return out;
}

torch::Tensor BlendshapeRig::apply(const torch::Tensor& weights) const {
  return apply_deltas(deltas(weights));
}

torch::Tensor BlendshapeRig::max_displacement() const {
  return basis_.reshape({kArkitCount, num_masked_vertices(), 3}).norm(2, 2).amax(1);
}

// ---------------------------------------------------------------------------------------------
// Regions

std::vector<std::string> BlendshapeRig::region_names() const {
  std::vector<std::string> names;
  for (const auto& kv : regions_) names.push_back(kv.first);
  return names;
}

bool BlendshapeRig::has_region(const std::string& name) const {
  return regions_.count(name) > 0;
}

torch::Tensor BlendshapeRig::region(const std::string& name) const {
  auto it = regions_.find(name);
  if (it == regions_.end()) {
    std::string known;
    for (const auto& kv : regions_) known += (known.empty() ? "" : ", ") + kv.first;
    throw DataError("rig " + quote(name_) + ": no region " + quote(name) +
                    " (known: " + (known.empty() ? "none" : known) + ")");
  }
  return rig_detail::index_tensor(it->second);
}

torch::Tensor BlendshapeRig::masked_region(const std::string& name) const {
  const torch::Tensor full = region(name);
  std::vector<int64_t> inverse(num_vertices(), -1);
  auto m = mask_.accessor<int64_t, 1>();
  for (int64_t i = 0; i < m.size(0); ++i) inverse[m[i]] = i;
  std::vector<int64_t> out;
  auto f = full.accessor<int64_t, 1>();
  for (int64_t i = 0; i < f.size(0); ++i)
    if (inverse[f[i]] >= 0) out.push_back(inverse[f[i]]);
  return rig_detail::index_tensor(out);
}

std::string BlendshapeRig::regions_text() const {
  return encode_regions(regions_, "vertex regions of rig '" + name_ + "' (" + std::to_string(num_vertices()) +
                                      " vertices; full-mesh 0-based indices, a-b = inclusive range)");
}

}  // namespace phonemenet
