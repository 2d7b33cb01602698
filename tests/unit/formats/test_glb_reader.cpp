// The .glb reader (formats/glb.h) against hostile files: sizes that wrap or overflow, accessors
// without data, compressed files, JSON fields of the wrong type. Each message names the file and the
// JSON path. The base file is tests/data/glb/tiny_morph.glb (one triangle, 2 targets, 3 frames):
//
//   accessors  0 POSITION VEC3 x3   1, 2 targets VEC3 x3   3 times SCALAR x3   4 weights SCALAR x6
//   bufferViews 0..4, one per accessor, in buffer 0 (the BIN chunk)
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/formats/glb.h"
#include "phonemenet/view/session.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

using nlohmann::json;

struct Glb {
  json doc;
  std::string bin;
};

Glb load(const std::string& file) {
  const GlbChunks c = parse_glb(test::read_file(test::test_data("glb/" + file)), file);
  return {json::parse(c.json), c.bin};
}

void put_u32(std::string& s, uint32_t v) {
  s.append(reinterpret_cast<const char*>(&v), 4);
}

std::string bytes_of(const Glb& g) {
  std::string j = g.doc.dump(), bin = g.bin;
  while (j.size() % 4) j.push_back(' ');
  while (bin.size() % 4) bin.push_back('\0');
  std::string out;
  put_u32(out, 0x46546C67u);
  put_u32(out, 2);
  put_u32(out, static_cast<uint32_t>(12 + 8 + j.size() + 8 + bin.size()));
  put_u32(out, static_cast<uint32_t>(j.size()));
  put_u32(out, 0x4E4F534Au);
  out += j;
  put_u32(out, static_cast<uint32_t>(bin.size()));
  put_u32(out, 0x004E4942u);
  return out + bin;
}

/// The tiny file with one change.
std::string tiny_with(const std::function<void(json&)>& change) {
  Glb g = load("tiny_morph.glb");
  change(g.doc);
  return bytes_of(g);
}

TEST(GlbReader, TheSeedAndTheExportersFilesPass) {
  const GlbAnimationInfo tiny =
      inspect_glb_bytes(test::read_file(test::test_data("glb/tiny_morph.glb")), "t.glb");
  EXPECT_EQ(tiny.frames, 3);
  EXPECT_EQ(tiny.targets, 2);
  EXPECT_DOUBLE_EQ(tiny.fps, 30);
  // What `synthesize` writes: 52 targets, the rate kept to a thousandth.
  const BlendshapeRig rig = BlendshapeRig::procedural({24, 24, 1.0});
  GlbOptions o;
  o.fps = 29.97;
  const GlbAnimationInfo exported = inspect_glb_bytes(encode_glb(rig, torch::rand({9, 52}), o), "e.glb");
  EXPECT_EQ(exported.frames, 9);
  EXPECT_EQ(exported.targets, 52);
  EXPECT_DOUBLE_EQ(exported.fps, 29.97);
  // glTF allows an accessor without a bufferView (zeros): a target that moves nothing.
  EXPECT_NO_THROW(
      inspect_glb_bytes(tiny_with([](json& d) {
                          d["accessors"].push_back({{"componentType", 5126}, {"count", 3}, {"type", "VEC3"}});
                          d["meshes"][0]["primitives"][0]["targets"][1]["POSITION"] = 5;
                        }),
                        "z.glb"));
  // Integral numbers written as 3.0 are integers.
  EXPECT_EQ(inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][3]["count"] = 3.0; }), "f.glb").frames,
            3);
}

TEST(GlbReader, CountsWhoseByteSizeWrapsAreRefused) {
  // 2^62 float times: count × 4 is 2^64, 0 in 64-bit arithmetic ("fits" any bufferView).
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][3]["count"] = uint64_t{1} << 62; }), "a.glb"),
      DataError, "a.glb: accessors[3].count: 4611686018427387904 SCALAR elements are more than");
  // 2^62 VEC3 float: × 12 wraps too.
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][1]["count"] = uint64_t{1} << 62; }), "a.glb"),
      DataError, "a.glb: accessors[1].count");
  // Within the element limit, the bytes still have to be in the bufferView.
  PN_EXPECT_THROW_WITH(inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][3]["count"] = 4; }), "a.glb"),
                       DataError, "a.glb: accessors[3]: 4 element(s) of 4 bytes from byte 0 need 16 bytes");
}

TEST(GlbReader, OffsetsPastInt64MaxAreRefused) {
  constexpr int64_t kMax = std::numeric_limits<int64_t>::max();
  // byteOffset + byteLength past INT64_MAX: a signed sum goes negative and passes "end <= BIN size".
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(
          tiny_with([](json& d) {
            d["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", kMax - 3}, {"byteLength", 8}});
          }),
          "a.glb"),
      DataError, "a.glb: bufferViews[5]: bytes 9223372036854775804..(past 2^63) run past the BIN chunk");
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][0]["byteOffset"] = kMax - 3; }), "a.glb"),
      DataError, "a.glb: accessors[0]: 3 element(s) of 12 bytes from byte 9223372036854775804 need more");
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["bufferViews"][2]["byteLength"] = 1000; }), "a.glb"),
      DataError, "a.glb: bufferViews[2]: bytes 72..1072 run past the BIN chunk");
}

TEST(GlbReader, AnAccessorWithoutABufferViewHasASaneCount) {
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) {
                          d["accessors"].push_back(
                              {{"componentType", 5126}, {"count", int64_t{1000000000000}}, {"type", "VEC3"}});
                          d["meshes"][0]["primitives"][0]["targets"][1]["POSITION"] = 5;
                        }),
                        "a.glb"),
      DataError, "a.glb: accessors[5].count: 1000000000000 VEC3 elements are more than the 2147483648");
  // A sparse accessor's sizes are checked as well.
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) {
                          d["accessors"][1]["sparse"] = {
                              {"count", 2},
                              {"indices", {{"bufferView", 0}, {"byteOffset", 32}, {"componentType", 5125}}},
                              {"values", {{"bufferView", 1}}}};
                        }),
                        "a.glb"),
      DataError, "a.glb: accessors[1].sparse.indices: 2 element(s) of 4 bytes from byte 32 need 40");
  PN_EXPECT_THROW_WITH(inspect_glb_bytes(tiny_with([](json& d) {
                                           d["accessors"][1]["sparse"] = {
                                               {"count", 4},
                                               {"indices", {{"bufferView", 0}, {"componentType", 5125}}},
                                               {"values", {{"bufferView", 1}}}};
                                         }),
                                         "a.glb"),
                       DataError, "a.glb: accessors[1].sparse.count: 4 is more than the 3");
}

TEST(GlbReader, CompressedFilesAreNamedNotCalledCorrupt) {
  const std::string meshopt = test::read_file(test::test_data("glb/meshopt_fallback.glb"));
  try {
    inspect_glb_bytes(meshopt, "m.glb");
    ADD_FAILURE() << "a meshopt file was accepted";
  } catch (const DataError& e) {
    const std::string m = e.what();
    EXPECT_NE(
        m.find("m.glb: bufferViews[0]: uses EXT_meshopt_compression, which this reader does not decode; "
               "re-export without mesh compression"),
        std::string::npos)
        << m;
    EXPECT_EQ(m.find("corrupt"), std::string::npos) << m;
  }
  // The same, required (as gltfpack -c writes it when there is no fallback).
  Glb g = load("meshopt_fallback.glb");
  g.doc["extensionsRequired"] = {"EXT_meshopt_compression"};
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(bytes_of(g), "m.glb"), DataError,
      "m.glb: extensionsRequired[0]: the file requires EXT_meshopt_compression, which this reader "
      "does not decode; re-export without mesh compression");
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["extensionsRequired"] = {"KHR_draco_mesh_compression"}; }),
                        "d.glb"),
      DataError,
      "d.glb: extensionsRequired[0]: the file requires KHR_draco_mesh_compression, which this reader");
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["extensionsRequired"] = {"EXT_made_up"}; }), "x.glb"),
      DataError,
      "x.glb: extensionsRequired[0]: the file requires the extension 'EXT_made_up', which this reader");
  // Quantized meshes are plain accessors (three.js reads them): accepted.
  EXPECT_NO_THROW(inspect_glb_bytes(tiny_with([](json& d) {
                                      d["extensionsUsed"] = {"KHR_mesh_quantization"};
                                      d["extensionsRequired"] = {"KHR_mesh_quantization"};
                                    }),
                                    "q.glb"));
  // The bytes of a meshopt bufferView's fallback are there: readable as they are.
  Glb with_fallback = load("tiny_morph.glb");
  with_fallback.doc["extensionsUsed"] = {"EXT_meshopt_compression"};
  with_fallback.doc["bufferViews"][0]["extensions"] = {{"EXT_meshopt_compression",
                                                        {{"buffer", 0},
                                                         {"byteOffset", 0},
                                                         {"byteLength", 36},
                                                         {"byteStride", 12},
                                                         {"count", 3},
                                                         {"mode", "ATTRIBUTES"}}}};
  EXPECT_EQ(inspect_glb_bytes(bytes_of(with_fallback), "w.glb").frames, 3);
}

TEST(GlbReader, WrongJsonTypesNameTheFileAndThePath) {
  const std::vector<std::pair<std::function<void(json&)>, std::string>> cases = {
      {[](json& d) { d["accessors"][3]["count"] = "x"; },
       "a.glb: accessors[3].count: expected a non-negative integer, got \"x\""},
      {[](json& d) { d["accessors"][3]["count"] = -3; },
       "a.glb: accessors[3].count: expected a non-negative integer, got -3"},
      {[](json& d) { d["accessors"][3]["bufferView"] = 1.5; },
       "a.glb: accessors[3].bufferView: expected a non-negative integer, got 1.5"},
      {[](json& d) { d["bufferViews"] = json::object(); },
       "a.glb: bufferViews: expected an array, got an object"},
      {[](json& d) { d["bufferViews"][1]["byteLength"] = nullptr; },
       "a.glb: bufferViews[1].byteLength: expected a non-negative integer, got null"},
      {[](json& d) { d["bufferViews"][1]["buffer"] = 4; },
       "a.glb: bufferViews[1].buffer: 4 names no entry of buffers (the file has 1)"},
      {[](json& d) { d["accessors"][0]["type"] = 3; }, "a.glb: accessors[0].type: expected a string, got 3"},
      {[](json& d) { d["accessors"][0]["componentType"] = 5124; },
       "a.glb: accessors[0].componentType: expected a glTF component type"},
      {[](json& d) { d["accessors"][3]["max"] = {"a"}; },
       "a.glb: accessors[3].max[0]: expected a number, got \"a\""},
      {[](json& d) { d["animations"][0]["channels"][0]["target"]["path"] = true; },
       "a.glb: animations[0].channels[0].target.path: expected a string, got true"},
      {[](json& d) { d["animations"][0]["samplers"][0]["input"] = 99; },
       "a.glb: animations[0].samplers[0].input: 99 names no entry of accessors"},
      {[](json& d) { d["animations"][0]["samplers"][0]["input"] = 0; },
       "a.glb: animations[0].samplers[0].input: the key times must be a SCALAR float accessor"},
      {[](json& d) { d["meshes"][0]["primitives"][0]["targets"] = "y"; },
       "a.glb: meshes[0].primitives[0].targets: expected an array, got \"y\""},
      {[](json& d) { d["meshes"][0]["primitives"][0]["targets"][0]["POSITION"] = "0"; },
       "a.glb: meshes[0].primitives[0].targets[0].POSITION: expected a non-negative integer"},
      {[](json& d) { d["meshes"][0] = 7; }, "a.glb: meshes[0]: expected an object, got 7"},
      {[](json& d) { d["buffers"][0]["byteLength"] = 99999; },
       "a.glb: buffers[0].byteLength: 99999 bytes, but the BIN chunk has 144: the file is cut or corrupt"},
      {[](json& d) { d["buffers"][0]["uri"] = "elsewhere.bin"; },
       "a.glb: bufferViews[0].buffer: buffer 0 cannot be read: its data are in 'elsewhere.bin'"},
      {[](json& d) { d = json::array({1}); }, "a.glb: the JSON chunk: expected an object, got an array"},
  };
  for (const auto& [change, message] : cases)
    PN_EXPECT_THROW_WITH(inspect_glb_bytes(tiny_with(change), "a.glb"), DataError, message);
}

/// Key time `k` of the tiny file (bufferView 3, from byte 108 of the BIN chunk) set to `t`.
void set_time(Glb& g, size_t k, float t) {
  std::memcpy(&g.bin[108 + 4 * k], &t, 4);
}

TEST(GlbReader, AWeightsOutputHoldsKeyTimesTimesTargets) {
  // 4 weights for 3 key times of 2 targets: the page would read past the samples it was given.
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][4]["count"] = 4; }), "a.glb"), DataError,
      "a.glb: animations[0].samplers[0]: its output (accessors[4]) holds 4 weights, but its input's 3 key "
      "times x 2 morph targets need 6");
  // CUBICSPLINE stores an in-tangent, a value and an out-tangent per key: three times as many.
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(
          tiny_with([](json& d) { d["animations"][0]["samplers"][0]["interpolation"] = "CUBICSPLINE"; }),
          "a.glb"),
      DataError, "holds 6 weights, but its input's 3 key times x 2 morph targets x 3 (CUBICSPLINE) need 18");
  EXPECT_EQ(
      inspect_glb_bytes(
          tiny_with([](json& d) { d["animations"][0]["samplers"][0]["interpolation"] = "STEP"; }), "s.glb")
          .frames,
      3);
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(
          tiny_with([](json& d) { d["animations"][0]["samplers"][0]["interpolation"] = "SMOOTH"; }), "a.glb"),
      DataError, "a.glb: animations[0].samplers[0].interpolation: expected LINEAR, STEP or CUBICSPLINE");
  // The count is per node: a weights channel on a node without morph targets animates nothing.
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) {
                          d["nodes"].push_back({{"name", "empty"}});
                          d["animations"][0]["channels"][0]["target"]["node"] = 1;
                        }),
                        "a.glb"),
      DataError,
      "a.glb: animations[0].channels[0].target.node: animates the weights of nodes[1], which has "
      "no mesh with morph targets");
}

TEST(GlbReader, KeyTimesAreReadFromTheBinChunk) {
  // The rate comes from the times themselves: 0, 0.5, 1 s is 2 fps, with or without min/max.
  Glb g = load("tiny_morph.glb");
  set_time(g, 1, 0.5f);
  set_time(g, 2, 1.0f);
  g.doc["accessors"][3].erase("min");
  g.doc["accessors"][3].erase("max");
  const GlbAnimationInfo two = inspect_glb_bytes(bytes_of(g), "t.glb");
  EXPECT_EQ(two.frames, 3);
  EXPECT_DOUBLE_EQ(two.fps, 2);
  // Strided: the times 0, 0.25, 0.5 every 8 bytes (a float of something else between).
  Glb s = load("tiny_morph.glb");
  const size_t at = s.bin.size();
  for (const float t : {0.0f, -7.0f, 0.25f, -7.0f, 0.5f, -7.0f})
    s.bin.append(reinterpret_cast<const char*>(&t), 4);
  s.doc["buffers"][0]["byteLength"] = s.bin.size();
  s.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", 24}, {"byteStride", 8}});
  s.doc["accessors"][3]["bufferView"] = 5;
  s.doc["accessors"][3]["max"] = {0.5};
  EXPECT_DOUBLE_EQ(inspect_glb_bytes(bytes_of(s), "s.glb").fps, 4);
  // A `max` of 1000 s over times that end at 2/30 s: a duration of 1000 s and 0.002 fps, before.
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][3]["max"] = {1000}; }), "a.glb"), DataError,
      "a.glb: animations[0].samplers[0].input: accessors[3].max says 1000, but the last key time is "
      "0.0666666701");
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with([](json& d) { d["accessors"][3]["min"] = {-1}; }), "a.glb"), DataError,
      "accessors[3].min says -1, but the first key time is 0");
  // Times that repeat, go back, are not numbers or are negative: the first bad index is named.
  const std::vector<std::pair<std::vector<float>, std::string>> bad = {
      {{0, 0.5f, 0.5f},
       "accessors[3] key time [2] is 0.5, not after key time [1] (0.5): key times must increase"},
      {{0, 0.5f, 0.25f}, "accessors[3] key time [2] is 0.25, not after key time [1] (0.5)"},
      {{0, std::numeric_limits<float>::quiet_NaN(), 1},
       "accessors[3] key time [1] is nan: key times must be finite"},
      {{0, std::numeric_limits<float>::infinity(), 1},
       "accessors[3] key time [1] is inf: key times must be finite"},
      {{-1, 0, 1}, "accessors[3] key time [0] is -1: key times must be finite and non-negative"},
  };
  for (const auto& [times, message] : bad) {
    Glb b = load("tiny_morph.glb");
    for (size_t k = 0; k < times.size(); ++k) set_time(b, k, times[k]);
    b.doc["accessors"][3].erase("min");
    b.doc["accessors"][3].erase("max");
    PN_EXPECT_THROW_WITH(inspect_glb_bytes(bytes_of(b), "a.glb"), DataError,
                         "a.glb: animations[0].samplers[0].input: " + message);
  }
}

TEST(GlbReader, KeyTimesNeedDataAndASaneCount) {
  // 2·10^9 times without a bufferView (under the element cap): 2 billion "frames" of zeros, before.
  const auto input = [](int64_t count) {
    return [count](json& d) {
      d["accessors"].push_back({{"componentType", 5126}, {"count", count}, {"type", "SCALAR"}});
      d["animations"][0]["samplers"][0]["input"] = 5;
    };
  };
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(tiny_with(input(2000000000)), "a.glb"), DataError,
      "a.glb: animations[0].samplers[0].input: accessors[5] holds 2000000000 key times, more than "
      "the 10000000 this reader accepts");
  PN_EXPECT_THROW_WITH(inspect_glb_bytes(tiny_with(input(3)), "a.glb"), DataError,
                       "a.glb: animations[0].samplers[0].input: accessors[5] has no bufferView");
  // The cap holds for all the samplers together: two of 6 million times over the same bytes.
  Glb g = load("tiny_morph.glb");
  constexpr int64_t kHalf = 6000000;
  const size_t at = g.bin.size();
  for (int64_t k = 0; k < kHalf; ++k) {
    const auto t = static_cast<float>(k);
    g.bin.append(reinterpret_cast<const char*>(&t), 4);
  }
  g.doc["bufferViews"].push_back({{"buffer", 0}, {"byteOffset", at}, {"byteLength", 4 * kHalf}});
  for (int k = 0; k < 2; ++k) {
    g.doc["accessors"].push_back(
        {{"bufferView", 5}, {"componentType", 5126}, {"count", kHalf}, {"type", "SCALAR"}});
    g.doc["animations"][0]["samplers"].push_back({{"input", 5 + k}, {"output", 4}});
  }
  PN_EXPECT_THROW_WITH(
      inspect_glb_bytes(bytes_of(g), "a.glb"), DataError,
      "a.glb: animations[0].samplers[2].input: accessors[6] holds 6000000 key times (12000003 in all "
      "the samplers), more than the 10000000 this reader accepts");
}

TEST(GlbReader, TheViewersCheckNamesThePath) {
  test::TempDir dir("glb_reader");
  const std::string path = dir.file("bad types.glb");
  test::write_file(path, tiny_with([](json& d) { d["accessors"][3]["count"] = "x"; }));
  PN_EXPECT_THROW_WITH(inspect_glb_animation(path), DataError,
                       path + ": accessors[3].count: expected a non-negative integer, got \"x\"");
  const std::string cut = dir.file("cut.glb");
  const std::string good = test::read_file(test::test_data("glb/tiny_morph.glb"));
  test::write_file(cut, good.substr(0, good.size() - 8));
  PN_EXPECT_THROW_WITH(inspect_glb_animation(cut), DataError, "not a complete .glb");
}

}  // namespace
}  // namespace phonemenet
