#include "phonemenet/export/gltf.h"

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cstring>

#include "datasets/rig.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/render.h"
#include "phonemenet/formats/arkit.h"

namespace phonemenet {

namespace gltf_detail {

constexpr int kFloat = 5126, kUnsignedInt = 5125;
constexpr int kArrayBuffer = 34962, kElementArrayBuffer = 34963;

// Appends raw bytes to the BIN chunk (4-byte aligned) as one bufferView + accessor; returns the accessor.
int add_accessor(nlohmann::json& doc, std::string& bin, const void* data, size_t bytes, int component,
                 int count, const char* type, int target, const nlohmann::json& min = nullptr,
                 const nlohmann::json& max = nullptr) {
  while (bin.size() % 4) bin.push_back('\0');
  nlohmann::json view = {{"buffer", 0}, {"byteOffset", bin.size()}, {"byteLength", bytes}};
  if (target) view["target"] = target;
  bin.append(static_cast<const char*>(data), bytes);
  doc["bufferViews"].push_back(view);
  nlohmann::json acc = {{"bufferView", doc["bufferViews"].size() - 1},
                        {"componentType", component},
                        {"count", count},
                        {"type", type}};
  if (!min.is_null()) acc["min"] = min;
  if (!max.is_null()) acc["max"] = max;
  doc["accessors"].push_back(acc);
  return static_cast<int>(doc["accessors"].size() - 1);
}

std::pair<nlohmann::json, nlohmann::json> vec3_bounds(const torch::Tensor& v) {
  torch::Tensor lo = std::get<0>(v.min(0)), hi = std::get<0>(v.max(0));
  nlohmann::json a = nlohmann::json::array(), b = nlohmann::json::array();
  for (int i = 0; i < 3; ++i) a.push_back(lo[i].item<float>()), b.push_back(hi[i].item<float>());
  return {a, b};
}

void append_u32(std::string& s, uint32_t v) {
  s.append(reinterpret_cast<const char*>(&v), 4);
}

}  // namespace gltf_detail

std::string encode_glb(const BlendshapeRig& rig, const torch::Tensor& weights, const GlbOptions& options) {
  const int64_t K = static_cast<int64_t>(arkit_names().size());
  if (!weights.defined() || weights.dim() != 2 || weights.size(1) != K || weights.size(0) < 1) {
    throw DataError("glb: weights must be [T, 52] with T >= 1");
  }
  if (!(options.fps > 0) || !(options.scale > 0)) throw DataError("glb: fps and scale must be > 0");
  torch::Tensor tris = triangulate_faces(rig.faces()).to(torch::kInt32).contiguous();
  if (tris.size(0) == 0) throw DataError("glb: rig '" + rig.name() + "' has no faces");
  torch::Tensor neutral = rig.neutral().to(torch::kFloat32).contiguous();
  const int64_t V = neutral.size(0), T = weights.size(0);

  nlohmann::json doc = {
      {"asset", {{"version", "2.0"}, {"generator", "phonemenet"}}},
      {"scene", 0},
      {"scenes", {{{"nodes", {0}}}}},
      {"nodes",
       {{{"name", options.name}, {"mesh", 0}, {"scale", {options.scale, options.scale, options.scale}}}}},
      {"materials",
       {{{"name", "skin"},
         {"pbrMetallicRoughness",
          {{"baseColorFactor", {0.8, 0.75, 0.7, 1.0}}, {"metallicFactor", 0.0}, {"roughnessFactor", 0.6}}},
         {"doubleSided", true}}}},
      {"bufferViews", nlohmann::json::array()},
      {"accessors", nlohmann::json::array()}};
  std::string bin;
  auto [lo, hi] = gltf_detail::vec3_bounds(neutral);
  const int pos =
      gltf_detail::add_accessor(doc, bin, neutral.data_ptr<float>(), neutral.numel() * 4, gltf_detail::kFloat,
                                static_cast<int>(V), "VEC3", gltf_detail::kArrayBuffer, lo, hi);
  const int idx = gltf_detail::add_accessor(doc, bin, tris.data_ptr<int32_t>(), tris.numel() * 4,
                                            gltf_detail::kUnsignedInt, static_cast<int>(tris.numel()),
                                            "SCALAR", gltf_detail::kElementArrayBuffer);
  nlohmann::json targets = nlohmann::json::array(), names = nlohmann::json::array(),
                 initial = nlohmann::json::array();
  torch::Tensor basis = rig.basis().to(torch::kFloat32);
  torch::Tensor mask = rig.mask();
  for (int64_t k = 0; k < K; ++k) {
    torch::Tensor full = torch::zeros({V, 3}, torch::kFloat32);
    full.index_copy_(0, mask, basis[k].view({-1, 3}));
    auto [tlo, thi] = gltf_detail::vec3_bounds(full);
    const int acc =
        gltf_detail::add_accessor(doc, bin, full.data_ptr<float>(), full.numel() * 4, gltf_detail::kFloat,
                                  static_cast<int>(V), "VEC3", gltf_detail::kArrayBuffer, tlo, thi);
    targets.push_back({{"POSITION", acc}});
    names.push_back(arkit_names()[static_cast<size_t>(k)]);
    initial.push_back(0.0);
  }
  doc["meshes"] = {{{"name", options.name},
                    {"primitives",
                     {{{"attributes", {{"POSITION", pos}}},
                       {"indices", idx},
                       {"material", 0},
                       {"mode", 4},
                       {"targets", targets}}}},
                    {"weights", initial},
                    {"extras", {{"targetNames", names}}}}};
  std::vector<float> times(static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t) times[static_cast<size_t>(t)] = static_cast<float>(t / options.fps);
  const int in = gltf_detail::add_accessor(doc, bin, times.data(), times.size() * 4, gltf_detail::kFloat,
                                           static_cast<int>(T), "SCALAR", 0, {times.front()}, {times.back()});
  torch::Tensor w = weights.to(torch::kFloat32).clamp(0, 1).contiguous();
  const int out = gltf_detail::add_accessor(doc, bin, w.data_ptr<float>(), w.numel() * 4, gltf_detail::kFloat,
                                            static_cast<int>(w.numel()), "SCALAR", 0);
  nlohmann::json sampler = {{"input", in}, {"output", out}, {"interpolation", "LINEAR"}};
  nlohmann::json channel = {{"sampler", 0}, {"target", {{"node", 0}, {"path", "weights"}}}};
  nlohmann::json animation = {{"name", options.name}};
  animation["samplers"] = nlohmann::json::array({sampler});
  animation["channels"] = nlohmann::json::array({channel});
  doc["animations"] = nlohmann::json::array({animation});
  while (bin.size() % 4) bin.push_back('\0');
  doc["buffers"] = {{{"byteLength", bin.size()}}};

  std::string json = doc.dump();
  while (json.size() % 4) json.push_back(' ');
  // The header's lengths are 32-bit: a larger file would wrap to a short, corrupt one.
  if (12 + 8 + json.size() + 8 + bin.size() > 0xFFFFFFFFu)
    throw DataError("encode_glb: " + std::to_string(12 + 8 + json.size() + 8 + bin.size()) +
                    " bytes, more than a .glb can hold (4 GiB): export fewer frames or a smaller rig");
  std::string glb;
  gltf_detail::append_u32(glb, 0x46546C67u);  // "glTF"
  gltf_detail::append_u32(glb, 2);
  gltf_detail::append_u32(glb, static_cast<uint32_t>(12 + 8 + json.size() + 8 + bin.size()));
  gltf_detail::append_u32(glb, static_cast<uint32_t>(json.size()));
  gltf_detail::append_u32(glb, 0x4E4F534Au);  // "JSON"
  glb += json;
  gltf_detail::append_u32(glb, static_cast<uint32_t>(bin.size()));
  gltf_detail::append_u32(glb, 0x004E4942u);  // "BIN\0"
  glb += bin;
  return glb;
}

void write_glb(const std::string& path, const BlendshapeRig& rig, const torch::Tensor& weights,
               const GlbOptions& options) {
  write_file_bytes(path, encode_glb(rig, weights, options));
}

}  // namespace phonemenet
