// BlendshapeRig: the GEMM, apply, regions, manifests, ICT-FaceKit, the procedural head, and
// `phonemenet data inspect` on rigs and meshes.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <tuple>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/textgrid.h"
#include "tests/support.h"

namespace phonemenet {

namespace test_rig_detail {

// A tiny square, two triangles:
//
//   3 ------ 2      y
//   |      / |      ^
//   |    /   |      |
//   |  /     |      +--> x
//   0 ------ 1
const char* kSquareObj =
    "v 0 0 0\n"
    "v 1 0 0\n"
    "v 1 1 0\n"
    "v 0 1 0\n"
    "f 1 2 3\n"
    "f 1 3 4\n";

// The same square with vertex 2 pushed up by 0.5 (a target mesh).
const char* kSquareTargetObj =
    "v 0 0 0\n"
    "v 1 0 0\n"
    "v 1 1.5 0\n"
    "v 0 1 0\n"
    "f 1 2 3\n"
    "f 1 3 4\n";

// A triangle (3 vertices): a wrong-size target.
const char* kTriangleObj =
    "v 0 0 0\n"
    "v 1 0 0\n"
    "v 0 1 0\n"
    "f 1 2 3\n";

int idx(const std::string& name) {
  return arkit_index(name);
}

// Max displacement per vertex [V] of shape `name` at weight 1 (full mesh).
torch::Tensor displacement(const BlendshapeRig& rig, const std::string& name) {
  torch::Tensor w = torch::zeros({1, kArkitCount});
  w[0][idx(name)] = 1;
  return (rig.apply(w)[0] - rig.neutral()).norm(2, 1);
}

const BlendshapeRig& procedural_rig() {
  static const BlendshapeRig rig = BlendshapeRig::procedural();
  return rig;
}

const BlendshapeRig* ict_rig() {
  static const BlendshapeRig* rig =
      test::ict_facekit_dir().empty()
          ? nullptr
          : new BlendshapeRig(BlendshapeRig::from_ict_folder(test::ict_facekit_dir()));
  return rig;
}

std::set<int64_t> as_set(const torch::Tensor& t) {
  std::set<int64_t> s;
  auto a = t.accessor<int64_t, 1>();
  for (int64_t i = 0; i < a.size(0); ++i) s.insert(a[i]);
  return s;
}

}  // namespace test_rig_detail

using test_rig_detail::displacement;
using test_rig_detail::idx;

// ---------------------------------------------------------------------------------------------
// Regions text

TEST(RigRegions, ParseEncodeRoundTrip) {
  const RegionMap r = parse_regions("# comment\n\nlips: 5 1-3\nupper_face: 7\nlips: 9\n", "r.txt", 10);
  ASSERT_EQ(r.size(), 2u);
  EXPECT_EQ(r.at("lips"), (std::vector<int64_t>{1, 2, 3, 5, 9}));
  EXPECT_EQ(r.at("upper_face"), (std::vector<int64_t>{7}));
  const std::string text = encode_regions(r, "made by a test");
  EXPECT_NE(text.find("# made by a test"), std::string::npos);
  EXPECT_NE(text.find("lips: 1-3 5 9"), std::string::npos);
  EXPECT_EQ(parse_regions(text, "again", 10), r);
}

TEST(RigRegions, BadInputNamesFileLineAndValue) {
  PN_EXPECT_THROW_WITH(parse_regions("lips: 1 x2\n", "r.txt", 10), FormatError,
                       "r.txt:1: region 'lips': expected an index or a-b, got 'x2'");
  PN_EXPECT_THROW_WITH(parse_regions("\nlips: 1 12\n", "r.txt", 10), FormatError,
                       "r.txt:2: region 'lips': index '12' out of range [0, 10)");
  PN_EXPECT_THROW_WITH(parse_regions("lips: 1 0-3\n", "r.txt", 10), FormatError,
                       "r.txt:1: region 'lips': index 1 repeated");
  PN_EXPECT_THROW_WITH(parse_regions("lips 1 2\n", "r.txt", 10), FormatError,
                       "r.txt:1: expected 'name: indices...'");
  PN_EXPECT_THROW_WITH(parse_regions("li ps: 1\n", "r.txt", 10), FormatError, "bad region name 'li ps'");
  PN_EXPECT_THROW_WITH(parse_regions("lips: 3-1\n", "r.txt", 10), FormatError, "got '3-1'");
}

// ---------------------------------------------------------------------------------------------
// GEMM and apply on a random rig built from parts

TEST(BlendshapeRig, DeltasEqualTheWeightedSumAndApplyScattersOnTheMask) {
  torch::manual_seed(3);
  const int64_t V = 7;
  const torch::Tensor neutral = torch::randn({V, 3});
  const torch::Tensor mask = torch::tensor(std::vector<int64_t>{1, 2, 4, 6});
  torch::Tensor basis = torch::randn({kArkitCount, 4 * 3});
  std::vector<bool> present(kArkitCount, true);
  present[idx("tongueOut")] = false;
  basis[idx("tongueOut")].zero_();
  const BlendshapeRig rig =
      BlendshapeRig::from_parts("toy", neutral, {}, mask, basis, present, {{"lips", {2, 4}}});
  EXPECT_EQ(rig.num_vertices(), V);
  EXPECT_EQ(rig.num_masked_vertices(), 4);

  const torch::Tensor w = torch::rand({5, kArkitCount});
  const torch::Tensor d = rig.deltas(w);
  ASSERT_EQ(d.sizes(), (std::vector<int64_t>{5, 12}));
  torch::Tensor expected = torch::zeros({5, 12});
  for (int64_t t = 0; t < 5; ++t)
    for (int k = 0; k < kArkitCount; ++k) expected[t] += w[t][k] * basis[k];
  EXPECT_TRUE(torch::allclose(d, expected, 1e-5, 1e-5));

  const torch::Tensor out = rig.apply(w);
  ASSERT_EQ(out.sizes(), (std::vector<int64_t>{5, V, 3}));
  for (int64_t v : {0, 3, 5}) EXPECT_TRUE(torch::equal(out.select(1, v), neutral[v].expand({5, 3})));
  const torch::Tensor moved = out.index_select(1, mask) - neutral.index_select(0, mask);
  EXPECT_TRUE(torch::allclose(moved.reshape({5, 12}), expected, 1e-5, 1e-5));

  EXPECT_EQ(test_rig_detail::as_set(rig.masked_region("lips")), (std::set<int64_t>{1, 2}));
  EXPECT_EQ(rig.max_displacement()[idx("tongueOut")].item<float>(), 0.0f);
  PN_EXPECT_THROW_WITH(rig.region("eyes"), DataError, "rig 'toy': no region 'eyes' (known: lips)");
}

// ---------------------------------------------------------------------------------------------
// Manifest

TEST(BlendshapeRig, ManifestTargetsDeltaFilesListsMaskAndRegions) {
  test::TempDir dir("rig_manifest");
  test::write_file(dir.file("neutral.obj"), test_rig_detail::kSquareObj);
  test::write_file(dir.file("up.obj"), test_rig_detail::kSquareTargetObj);
  // A delta field for the masked vertices 0..2 only ([Vm, 3]): vertex 1 moves +x by 0.25.
  write_npy(dir.file("close.npy"),
            torch::tensor({0.f, 0.f, 0.f, 0.25f, 0.f, 0.f, 0.f, 0.f, 0.f}).reshape({3, 3}));
  test::write_file(dir.file("regions.txt"), "lips: 0-1\nupper_face: 2-3\n");
  test::write_file(dir.file("rig.yaml"),
                   "name: square\n"
                   "neutral: neutral.obj\n"
                   "targets:\n"
                   "  jawOpen: up.obj\n"
                   "  mouthClose: close.npy\n"
                   "  browInnerUp: [up.obj, up.obj]\n"
                   "mask: \"0-2\"\n"
                   "regions: regions.txt\n");
  const BlendshapeRig rig = BlendshapeRig::load(dir.path().string());  // folder with rig.yaml
  EXPECT_EQ(rig.name(), "square");
  EXPECT_EQ(rig.num_vertices(), 4);
  EXPECT_EQ(rig.num_masked_vertices(), 3);
  EXPECT_EQ(rig.faces().size(0), 2);
  EXPECT_TRUE(rig.present()[idx("jawOpen")]);
  EXPECT_TRUE(rig.present()[idx("mouthClose")]);
  EXPECT_FALSE(rig.present()[idx("eyeBlinkLeft")]);
  EXPECT_FLOAT_EQ(rig.basis()[idx("jawOpen")][2 * 3 + 1].item<float>(), 0.5f);
  EXPECT_FLOAT_EQ(rig.basis()[idx("browInnerUp")][2 * 3 + 1].item<float>(), 1.0f);  // the list sums
  EXPECT_FLOAT_EQ(rig.basis()[idx("mouthClose")][1 * 3 + 0].item<float>(), 0.25f);
  EXPECT_EQ(rig.region_names(), (std::vector<std::string>{"lips", "upper_face"}));
  EXPECT_EQ(test_rig_detail::as_set(rig.masked_region("upper_face")), (std::set<int64_t>{2}));
  EXPECT_EQ(parse_regions(rig.regions_text(), "x", 4), rig.regions());
}

TEST(BlendshapeRig, BadManifestsAreRejectedWithLocation) {
  test::TempDir dir("rig_bad");
  test::write_file(dir.file("neutral.obj"), test_rig_detail::kSquareObj);
  test::write_file(dir.file("tri.obj"), test_rig_detail::kTriangleObj);
  auto manifest = [&](const std::string& body) {
    test::write_file(dir.file("rig.yaml"), "neutral: neutral.obj\n" + body);
    return dir.file("rig.yaml");
  };
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("targets:\n  jawOpn: tri.obj\n")), ConfigError,
                       "did you mean 'jawOpen'");
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("regons: r.txt\n")), ConfigError,
                       "regons: unknown key");
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("targets:\n  jawOpen: missing.obj\n")),
                       DataError, "rig.yaml:3: targets.jawOpen: file");
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("targets:\n  jawOpen: missing.obj\n")),
                       DataError, "missing.obj' not found");
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("targets:\n  jawOpen: tri.obj\n")), DataError,
                       "tri.obj: 3 vertices but the neutral");
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("targets:\n  jawOpen: tri.obj\n")), DataError,
                       "has 4");
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("mask: \"0-9\"\n")), ConfigError,
                       "mask: index '0-9' out of range [0, 4)");
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("mask: \"a\"\n")), ConfigError, "got 'a'");
  write_npy(dir.file("bad.npy"), torch::full({4, 3}, std::nan("")));
  PN_EXPECT_THROW_WITH(BlendshapeRig::from_manifest(manifest("targets:\n  jawOpen: bad.npy\n")), DataError,
                       "bad.npy: non-finite value");
  PN_EXPECT_THROW_WITH(BlendshapeRig::load(dir.file("nothing.txt")), DataError, "nothing.txt");
}

// ---------------------------------------------------------------------------------------------
// ICT-FaceKit (skipped when ../shared/ict-facekit is absent)

TEST(BlendshapeRig, IctFaceKitFolder) {
  const BlendshapeRig* rig = test_rig_detail::ict_rig();
  if (!rig) GTEST_SKIP() << "ICT-FaceKit not present";
  EXPECT_EQ(rig->name(), "ict_facekit");
  EXPECT_EQ(rig->num_vertices(), 26719);
  EXPECT_EQ(rig->num_masked_vertices(), 9409);  // face area 0..9408
  EXPECT_EQ(rig->mask()[-1].item<int64_t>(), 9408);
  int present = 0;
  for (bool p : rig->present()) present += p;
  EXPECT_EQ(present, 51);
  EXPECT_FALSE(rig->present()[idx("tongueOut")]);
  EXPECT_EQ(rig->max_displacement()[idx("tongueOut")].item<float>(), 0.0f);
  EXPECT_NEAR(rig->max_displacement()[idx("jawOpen")].item<float>(), 4.2, 0.2);

  // browInnerUp = (browInnerUp_L - neutral) + (browInnerUp_R - neutral) on the mask.
  const std::string dir = test::ict_facekit_dir();
  const torch::Tensor n = read_mesh(dir + "/generic_neutral_mesh.obj").vertices.slice(0, 0, 9409);
  const torch::Tensor l = read_mesh(dir + "/browInnerUp_L.obj").vertices.slice(0, 0, 9409);
  const torch::Tensor r = read_mesh(dir + "/browInnerUp_R.obj").vertices.slice(0, 0, 9409);
  EXPECT_TRUE(
      torch::allclose(rig->basis()[idx("browInnerUp")], ((l - n) + (r - n)).reshape({-1}), 1e-5, 1e-5));

  // deltas() of a one-hot jawOpen weight is the jawOpen OBJ minus the neutral on the masked vertices.
  torch::Tensor w = torch::zeros({1, 52});
  w[0][idx("jawOpen")] = 1.0;
  const torch::Tensor jaw = read_mesh(dir + "/jawOpen.obj").vertices.slice(0, 0, 9409);
  EXPECT_TRUE(torch::allclose(rig->deltas(w)[0], (jaw - n).reshape({-1}), 1e-5, 1e-5));

  for (const char* name : {"lips", "upper_face", "eyes", "back_head"}) {
    ASSERT_TRUE(rig->has_region(name)) << name;
    EXPECT_GT(rig->region(name).numel(), 50) << name;
  }
  const auto lips = test_rig_detail::as_set(rig->region("lips"));
  for (int64_t v : test_rig_detail::as_set(rig->region("upper_face"))) EXPECT_EQ(lips.count(v), 0u) << v;
  // The lips move under jawOpen much more than the upper face does.
  const torch::Tensor d = displacement(*rig, "jawOpen");
  EXPECT_GT(d.index_select(0, rig->region("lips")).mean().item<float>(),
            5 * d.index_select(0, rig->region("upper_face")).mean().item<float>());
}

// ---------------------------------------------------------------------------------------------
// Procedural head

TEST(ProceduralRig, IsDeterministicAndSized) {
  const BlendshapeRig& a = test_rig_detail::procedural_rig();
  const BlendshapeRig b = BlendshapeRig::procedural();
  EXPECT_TRUE(torch::equal(a.neutral(), b.neutral()));
  EXPECT_TRUE(torch::equal(a.basis(), b.basis()));
  EXPECT_TRUE(torch::equal(a.faces(), b.faces()));
  EXPECT_GE(a.num_vertices(), 2000);
  EXPECT_LE(a.num_vertices(), 6000);
  EXPECT_LT(a.num_masked_vertices(), a.num_vertices());
  EXPECT_EQ(a.faces().size(1), 3);
  for (bool p : a.present()) EXPECT_TRUE(p);
  const BlendshapeRig coarse = BlendshapeRig::procedural(ProceduralRigOptions{32, 32, 1.0});
  EXPECT_LT(coarse.num_vertices(), a.num_vertices());
  PN_EXPECT_THROW_WITH(BlendshapeRig::procedural(ProceduralRigOptions{8, 32, 1.0}), ConfigError, "rings");
}

TEST(ProceduralRig, EveryShapeMovesSomethingAndOnlyInsideTheMask) {
  const BlendshapeRig& rig = test_rig_detail::procedural_rig();
  const torch::Tensor md = rig.max_displacement();
  for (int k = 0; k < kArkitCount; ++k) EXPECT_GT(md[k].item<float>(), 0.1f) << arkit_names()[k];
  for (const char* r : {"back_head"}) EXPECT_EQ(rig.masked_region(r).numel(), 0) << "the mask drops " << r;
}

TEST(ProceduralRig, ShapesAreLocalised) {
  const BlendshapeRig& rig = test_rig_detail::procedural_rig();
  const torch::Tensor p = rig.neutral();
  const torch::Tensor x = p.select(1, 0), y = p.select(1, 1);
  auto max_where = [](const torch::Tensor& d, const torch::Tensor& sel) {
    return sel.any().item<bool>() ? d.masked_select(sel).max().item<float>() : 0.0f;
  };
  // jawOpen: the chin goes down; the forehead does not move.
  {
    torch::Tensor w = torch::zeros({1, kArkitCount});
    w[0][idx("jawOpen")] = 1;
    const torch::Tensor moved = rig.apply(w)[0] - p;
    const torch::Tensor chin = (y < -7.0) & (y > -10.0) & (p.select(1, 2) > 5.0);
    EXPECT_LT(moved.select(1, 1).masked_select(chin).mean().item<float>(), -2.0f);
    EXPECT_EQ(max_where(moved.norm(2, 1), y > 1.0), 0.0f);
  }
  // eyeBlinkLeft moves only vertices on the left (+x) around the eye.
  for (const char* name :
       {"eyeBlinkLeft", "eyeSquintLeft", "eyeLookInLeft", "browDownLeft", "mouthSmileLeft"}) {
    const torch::Tensor d = displacement(rig, name);
    EXPECT_EQ(max_where(d, x < 0.0), 0.0f) << name;
    EXPECT_GT(max_where(d, x > 0.0), 0.1f) << name;
  }
  for (const char* name : {"eyeBlinkRight", "mouthFrownRight", "cheekSquintRight", "noseSneerRight"})
    EXPECT_EQ(max_where(displacement(rig, name), x > 0.0), 0.0f) << name;
  // The blink stays in the eye area; mouthClose stays in the mouth area.
  {
    const torch::Tensor d = displacement(rig, "eyeBlinkLeft");
    EXPECT_EQ(max_where(d, (y < 0.0) | (y > 3.5)), 0.0f);
    const torch::Tensor eye = rig.region("eye_left");
    EXPECT_GT(d.index_select(0, eye).max().item<float>(), 1.0f);
  }
  for (const char* name : {"mouthClose", "mouthPucker", "mouthFunnel", "mouthRollLower", "mouthRollUpper"}) {
    const torch::Tensor d = displacement(rig, name);
    EXPECT_EQ(max_where(d, (y > -2.5) | (y < -7.0)), 0.0f) << name;
    EXPECT_GT(d.index_select(0, rig.region("lips")).max().item<float>(), 0.2f) << name;
  }
  for (const char* name : {"browInnerUp", "browOuterUpLeft", "browDownRight"})
    EXPECT_EQ(max_where(displacement(rig, name), y < 1.0), 0.0f) << name;
  // tongueOut moves the tongue only.
  {
    const torch::Tensor d = displacement(rig, "tongueOut");
    std::vector<bool> is_tongue(rig.num_vertices(), false);
    for (int64_t v : test_rig_detail::as_set(rig.region("tongue"))) is_tongue[v] = true;
    float outside = 0;
    for (int64_t v = 0; v < rig.num_vertices(); ++v)
      if (!is_tongue[v]) outside = std::max(outside, d[v].item<float>());
    EXPECT_EQ(outside, 0.0f);
    EXPECT_GT(d.max().item<float>(), 2.0f);
  }
}

TEST(ProceduralRig, JawOpenOpensAGapBetweenTheLips) {
  const BlendshapeRig& rig = test_rig_detail::procedural_rig();
  const torch::Tensor p = rig.neutral();
  // Slit vertex pairs: same neutral position, different vertices.
  std::map<std::tuple<float, float, float>, std::vector<int64_t>> by_pos;
  for (int64_t v : test_rig_detail::as_set(rig.region("lips")))
    by_pos[{p[v][0].item<float>(), p[v][1].item<float>(), p[v][2].item<float>()}].push_back(v);
  std::vector<std::pair<int64_t, int64_t>> pairs;
  for (const auto& kv : by_pos)
    if (kv.second.size() == 2) pairs.emplace_back(kv.second[0], kv.second[1]);
  ASSERT_GE(pairs.size(), 5u);
  torch::Tensor w = torch::zeros({1, kArkitCount});
  w[0][idx("jawOpen")] = 1;
  const torch::Tensor open = rig.apply(w)[0];
  float min_gap = 1e9;
  for (const auto& [a, b] : pairs) min_gap = std::min(min_gap, (open[a] - open[b]).norm().item<float>());
  EXPECT_GT(min_gap, 1.0f);  // centimetres at the centre and corners of the slit
  // mouthClose with jawOpen brings them back together partly.
  w[0][idx("mouthClose")] = 1;
  const torch::Tensor closed = rig.apply(w)[0];
  float gap_open = 0, gap_closed = 0;
  for (const auto& [a, b] : pairs) {
    gap_open += (open[a] - open[b]).norm().item<float>();
    gap_closed += (closed[a] - closed[b]).norm().item<float>();
  }
  EXPECT_LT(gap_closed, gap_open);
}

TEST(ProceduralRig, RegionsAreNonEmptyAndDisjointWhereTheyShouldBe) {
  const BlendshapeRig& rig = test_rig_detail::procedural_rig();
  for (const char* r : {"lips", "upper_face", "eyes", "eye_left", "eye_right", "back_head", "nose", "tongue"})
    EXPECT_GT(rig.region(r).numel(), 10) << r;
  auto disjoint = [&](const char* a, const char* b) {
    const auto sa = test_rig_detail::as_set(rig.region(a));
    for (int64_t v : test_rig_detail::as_set(rig.region(b)))
      if (sa.count(v)) return false;
    return true;
  };
  EXPECT_TRUE(disjoint("lips", "upper_face"));
  EXPECT_TRUE(disjoint("lips", "eyes"));
  EXPECT_TRUE(disjoint("eye_left", "eye_right"));
  EXPECT_TRUE(disjoint("back_head", "upper_face"));
  EXPECT_TRUE(disjoint("back_head", "lips"));
  EXPECT_EQ(rig.masked_region("lips").numel(), rig.region("lips").numel());
  EXPECT_EQ(parse_regions(rig.regions_text(), "procedural", rig.num_vertices()), rig.regions());
}

// ---------------------------------------------------------------------------------------------
// `phonemenet data inspect`

TEST(DataInspect, RigAndMeshAndNpyGiveOneJsonLineEach) {
  test::TempDir dir("inspect");
  test::write_file(dir.file("square.obj"), test_rig_detail::kSquareObj);
  write_npy(dir.file("a.npy"), torch::zeros({2, 3}, torch::kFloat64));
  const test::CliResult r =
      test::run_cli({"data", "inspect", "procedural", dir.file("square.obj"), dir.file("a.npy")});
  ASSERT_EQ(r.code, 0) << r.err;
  std::istringstream lines(r.out);
  std::string line;
  std::vector<nlohmann::json> js;
  while (std::getline(lines, line)) js.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(js.size(), 3u);
  const BlendshapeRig& rig = test_rig_detail::procedural_rig();
  EXPECT_EQ(js[0]["kind"], "rig");
  EXPECT_EQ(js[0]["vertices"], rig.num_vertices());
  EXPECT_EQ(js[0]["masked_vertices"], rig.num_masked_vertices());
  EXPECT_EQ(js[0]["shapes_present"].size(), 52u);
  EXPECT_TRUE(js[0]["shapes_absent"].empty());
  EXPECT_NEAR(js[0]["max_displacement"]["jawOpen"].get<double>(),
              rig.max_displacement()[idx("jawOpen")].item<float>(), 1e-5);
  EXPECT_EQ(js[0]["regions"]["lips"]["vertices"], rig.region("lips").numel());
  EXPECT_EQ(js[1]["kind"], "mesh");
  EXPECT_EQ(js[1]["vertices"], 4);
  EXPECT_EQ(js[1]["faces"], 2);
  EXPECT_EQ(js[1]["face_size"], 3);
  EXPECT_EQ(js[2]["kind"], "npy");
  EXPECT_EQ(js[2]["shape"], nlohmann::json::array({2, 3}));
  EXPECT_EQ(js[2]["dtype"], "float64");
}

TEST(DataInspect, TakesAndTextGrids) {
  test::TempDir dir("inspect_takes");
  write_llf_csv(dir.file("take.csv"), torch::rand({12, kArkitCount}), 30.0);
  TextGrid tg;
  tg.xmax = 1.0;
  TextGridTier words;
  words.name = "words";
  words.xmax = 1.0;
  words.intervals = {{0.0, 0.4, "hello"}, {0.4, 1.0, "world"}};
  TextGridTier marks;
  marks.name = "marks";
  marks.is_interval = false;
  marks.xmax = 1.0;
  marks.points = {{0.5, "x"}};
  tg.tiers = {words, marks};
  write_textgrid(dir.file("a.TextGrid"), tg);
  const test::CliResult r = test::run_cli({"data", "inspect", dir.file("take.csv"), dir.file("a.TextGrid")});
  ASSERT_EQ(r.code, 0) << r.err;
  std::istringstream lines(r.out);
  std::string line;
  std::getline(lines, line);
  const nlohmann::json take = nlohmann::json::parse(line);
  EXPECT_EQ(take["kind"], "llf_csv");
  EXPECT_EQ(take["frames"], 12);
  EXPECT_NEAR(take["fps"].get<double>(), 30.0, 1e-6);
  EXPECT_EQ(take["shapes_found"].size(), 52u);
  std::getline(lines, line);
  const nlohmann::json grid = nlohmann::json::parse(line);
  EXPECT_EQ(grid["kind"], "textgrid");
  ASSERT_EQ(grid["tiers"].size(), 2u);
  EXPECT_EQ(grid["tiers"][0]["name"], "words");
  EXPECT_EQ(grid["tiers"][0]["kind"], "interval");
  EXPECT_EQ(grid["tiers"][0]["intervals"], 2);
  EXPECT_EQ(grid["tiers"][1]["kind"], "point");
  EXPECT_EQ(grid["tiers"][1]["points"], 1);
}

TEST(DataInspect, UnknownPathsAndExtensionsFailNamingThePath) {
  test::TempDir dir("inspect_bad");
  test::write_file(dir.file("notes.xyz"), "hello");
  test::CliResult r = test::run_cli({"data", "inspect", dir.file("notes.xyz")});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("error: "), std::string::npos);
  EXPECT_NE(r.err.find("notes.xyz"), std::string::npos) << r.err;
  r = test::run_cli({"data", "inspect", dir.file("missing.obj")});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("missing.obj: no such file"), std::string::npos) << r.err;
}

// Writes preview meshes for scripts/render_rig_preview.py when PHONEMENET_RIG_PREVIEW_DIR is set.
TEST(ProceduralRig, WritesPreviewMeshesWhenAsked) {
  const char* out = std::getenv("PHONEMENET_RIG_PREVIEW_DIR");
  if (!out) GTEST_SKIP() << "set PHONEMENET_RIG_PREVIEW_DIR to write preview meshes";
  const char* spec = std::getenv("PHONEMENET_RIG_PREVIEW_RIG");
  const BlendshapeRig rig = spec ? BlendshapeRig::load(spec) : BlendshapeRig::procedural();
  std::filesystem::create_directories(out);
  write_npy(std::string(out) + "/faces.npy", rig.faces());
  torch::Tensor label = torch::zeros({rig.num_vertices()}, torch::kInt64);
  for (const auto& [name, value] : std::vector<std::pair<std::string, int64_t>>{
           {"upper_face", 5}, {"eyeballs", 1}, {"mouth_interior", 2}, {"tongue", 3}, {"lips", 4}})
    if (rig.has_region(name)) label.index_fill_(0, rig.region(name), value);
  write_npy(std::string(out) + "/labels.npy", label);
  for (const char* name : {"neutral", "jawOpen", "mouthSmileLeft", "eyeBlinkLeft", "mouthPucker", "tongueOut",
                           "browInnerUp", "cheekPuff", "mouthFunnel", "eyeLookInLeft"}) {
    torch::Tensor w = torch::zeros({1, kArkitCount});
    if (std::string(name) == "mouthSmileLeft") {
      w[0][idx("mouthSmileLeft")] = 1;
      w[0][idx("mouthSmileRight")] = 1;
    } else if (std::string(name) == "tongueOut") {
      w[0][idx("tongueOut")] = 1;
      w[0][idx("jawOpen")] = 0.6;
    } else if (std::string(name) == "eyeBlinkLeft") {
      w[0][idx("eyeBlinkLeft")] = 1;
    } else if (std::string(name) != "neutral") {
      w[0][idx(name)] = 1;
    }
    write_npy(std::string(out) + "/" + name + ".npy", rig.apply(w)[0]);
  }
}

}  // namespace phonemenet
