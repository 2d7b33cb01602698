// Exports (export/): the ARKit solve, glTF binary, LLF CSV round trip, PNG, the OSMesa renderer,
// ffmpeg video, the export directory and `phonemenet render`.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>

#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/arkit_solve.h"
#include "phonemenet/export/exporters.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/export/image.h"
#include "phonemenet/export/render.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/g2p.h"
#include "tests/support.h"

namespace phonemenet {

namespace test_export_detail {

const BlendshapeRig& small_rig() {
  static const BlendshapeRig rig = BlendshapeRig::procedural({24, 24, 1.0});
  return rig;
}

// Sparse random weights [T, 52] in [0, 1] on the rig's present shapes, smooth over time.
torch::Tensor random_weights(const BlendshapeRig& rig, int64_t T, uint64_t seed) {
  torch::manual_seed(seed);
  torch::Tensor w = torch::rand({T, 52}) * (torch::rand({1, 52}) < 0.3).to(torch::kFloat32);
  for (int64_t k = 0; k < 52; ++k) {
    if (!rig.present()[static_cast<size_t>(k)]) w.select(1, k).zero_();
  }
  return w;
}

bool osmesa_available() {
  try {
    check_osmesa_available();
    return true;
  } catch (const DataError&) {
    return false;
  }
}

bool ffmpeg_available() {
  try {
    find_ffmpeg();
    return true;
  } catch (const DataError&) {
    return false;
  }
}

// Share of pixels whose channels differ by more than 8 levels.
double changed_share(const Image& a, const Image& b) {
  int64_t n = 0;
  for (size_t i = 0; i < a.rgb.size(); i += 3) {
    for (int c = 0; c < 3; ++c) {
      if (std::abs(int(a.rgb[i + c]) - int(b.rgb[i + c])) > 8) {
        ++n;
        break;
      }
    }
  }
  return static_cast<double>(n) / (a.width * a.height);
}

}  // namespace test_export_detail

using test_export_detail::small_rig;

TEST(ArkitSolve, RecoversKnownWeightsAndReportsResidual) {
  const BlendshapeRig& rig = small_rig();
  torch::Tensor w = test_export_detail::random_weights(rig, 12, 3);
  torch::Tensor d = rig.deltas(w);
  ArkitSolveResult r = solve_arkit_weights(d, rig, {0.0, 500, 1e-9});
  std::cout << "[ arkit solve ] exact data: rms " << r.rms_error << " max " << r.max_error << " relative "
            << r.relative_error << " after " << r.sweeps << " sweeps\n";
  EXPECT_LT(r.relative_error, 0.02);
  EXPECT_GE(r.weights.min().item<float>(), 0.0f);
  EXPECT_LE(r.weights.max().item<float>(), 1.0f);
  // The fit reproduces the deltas (weights may differ where shapes are nearly collinear).
  EXPECT_LT((rig.deltas(r.weights) - d).abs().max().item<float>(), 0.05f * d.abs().max().item<float>());

  // Deltas outside the span (noise) leave a residual that is reported, not hidden.
  torch::manual_seed(4);
  torch::Tensor noisy = d + 0.05 * torch::randn_like(d);
  ArkitSolveResult rn = solve_arkit_weights(noisy, rig);
  std::cout << "[ arkit solve ] noise 0.05: rms " << rn.rms_error << " relative " << rn.relative_error
            << "\n";
  EXPECT_GT(rn.rms_error, r.rms_error);
  EXPECT_GT(rn.rms_error, 0.03);
  // The prepared solver gives the same weights; its Gram-matrix residual (stream's per-frame path,
  // no [T, D] product) equals the per-vertex one.
  const ArkitSolver solver(rig, ArkitSolveOptions{});
  const ArkitSolveResult quick = solver.solve(noisy, false);
  EXPECT_TRUE(torch::equal(quick.weights, rn.weights));
  EXPECT_NEAR(quick.rms_error, rn.rms_error, 1e-9 * rn.rms_error);
  EXPECT_NEAR(quick.relative_error, rn.relative_error, 1e-9);
  EXPECT_TRUE(std::isnan(quick.max_error));

  // Out-of-range targets are clamped to the box: 2x a weight-1 shape gives weight 1.
  torch::Tensor one = torch::zeros({1, 52});
  one[0][arkit_index("jawOpen")] = 1;
  EXPECT_NEAR(solve_arkit_weights(rig.deltas(one) * 2, rig).weights[0][arkit_index("jawOpen")].item<float>(),
              1.0f, 1e-6);
  EXPECT_EQ(solve_arkit_weights(-rig.deltas(one), rig).weights[0][arkit_index("jawOpen")].item<float>(),
            0.0f);
}

TEST(ArkitSolve, SmoothingReducesJitterAndRejectsBadInput) {
  const BlendshapeRig& rig = small_rig();
  torch::manual_seed(5);
  torch::Tensor w = torch::zeros({40, 52});
  w.select(1, arkit_index("jawOpen")).copy_(0.5 + 0.3 * torch::randn({40}).clamp(-1, 1));
  torch::Tensor d = rig.deltas(w);
  // Squared frame-to-frame change, summed over shapes (what the smoothing term penalises).
  auto jitter = [](const torch::Tensor& x) {
    return (x.slice(0, 1) - x.slice(0, 0, -1)).pow(2).sum().item<double>();
  };
  ArkitSolveResult raw = solve_arkit_weights(d, rig, {0.0, 300, 1e-7});
  ArkitSolveResult smooth = solve_arkit_weights(d, rig, {20.0, 300, 1e-7});
  std::cout << "[ arkit solve ] jitter raw " << jitter(raw.weights) << " smoothed " << jitter(smooth.weights)
            << "; rms residual raw " << raw.rms_error << " smoothed " << smooth.rms_error << "\n";
  EXPECT_LT(jitter(smooth.weights), 0.7 * jitter(raw.weights));
  EXPECT_GT(smooth.rms_error, raw.rms_error);  // smoothing trades fit for steadiness
  PN_EXPECT_THROW_WITH(solve_arkit_weights(torch::zeros({3, 7}), rig), DataError, "deltas must be");
  PN_EXPECT_THROW_WITH(solve_arkit_weights(d, rig, {-1.0, 10, 0}), DataError, "smoothing");
}

TEST(Gltf, GlbParsesBackWithMorphTargetsAndA30FpsTrack) {
  const BlendshapeRig& rig = small_rig();
  const int64_t T = 7;
  torch::Tensor w = test_export_detail::random_weights(rig, T, 1);
  const std::string glb = encode_glb(rig, w);
  GlbChunks chunks = parse_glb(glb, "a.glb");
  nlohmann::json doc = nlohmann::json::parse(chunks.json);
  EXPECT_EQ(doc["asset"]["version"], "2.0");
  ASSERT_EQ(doc["buffers"].size(), 1u);
  EXPECT_EQ(doc["buffers"][0]["byteLength"].get<size_t>(), chunks.bin.size());
  for (const auto& view : doc["bufferViews"]) {
    EXPECT_LE(view["byteOffset"].get<size_t>() + view["byteLength"].get<size_t>(), chunks.bin.size());
    EXPECT_EQ(view["byteOffset"].get<size_t>() % 4, 0u);
  }
  const auto& prim = doc["meshes"][0]["primitives"][0];
  ASSERT_EQ(prim["targets"].size(), 52u);
  EXPECT_EQ(doc["meshes"][0]["extras"]["targetNames"][0], arkit_names()[0]);
  EXPECT_EQ(doc["meshes"][0]["weights"].size(), 52u);
  const auto& pos = doc["accessors"][prim["attributes"]["POSITION"].get<int>()];
  EXPECT_EQ(pos["count"].get<int64_t>(), rig.num_vertices());
  EXPECT_EQ(pos["min"].size(), 3u);
  // Accessor data: a helper that returns the floats of an accessor.
  auto floats = [&](int accessor) {
    const auto& acc = doc["accessors"][accessor];
    const auto& view = doc["bufferViews"][acc["bufferView"].get<int>()];
    EXPECT_EQ(acc["componentType"], 5126);
    std::vector<float> out(view["byteLength"].get<size_t>() / 4);
    std::memcpy(out.data(), chunks.bin.data() + view["byteOffset"].get<size_t>(), out.size() * 4);
    return out;
  };
  // jawOpen's morph target equals the rig's basis row scattered onto the full mesh.
  const int jaw = arkit_index("jawOpen");
  std::vector<float> target = floats(prim["targets"][jaw]["POSITION"].get<int>());
  torch::Tensor full = torch::zeros({rig.num_vertices(), 3});
  full.index_copy_(0, rig.mask(), rig.basis()[jaw].view({-1, 3}));
  EXPECT_TRUE(torch::equal(torch::from_blob(target.data(), {rig.num_vertices(), 3}), full));
  // Indices are triangles within range.
  const auto& idx = doc["accessors"][prim["indices"].get<int>()];
  EXPECT_EQ(idx["componentType"], 5125);
  EXPECT_EQ(idx["count"].get<int64_t>() % 3, 0);
  // The animation: times t/30, outputs = the weights.
  const auto& anim = doc["animations"][0];
  EXPECT_EQ(anim["channels"][0]["target"]["path"], "weights");
  std::vector<float> times = floats(anim["samplers"][0]["input"].get<int>());
  ASSERT_EQ(times.size(), static_cast<size_t>(T));
  for (int64_t t = 0; t < T; ++t)
    EXPECT_FLOAT_EQ(times[static_cast<size_t>(t)], static_cast<float>(t / 30.0));
  EXPECT_FLOAT_EQ(doc["accessors"][anim["samplers"][0]["input"].get<int>()]["max"][0].get<float>(),
                  6.0f / 30);
  std::vector<float> out = floats(anim["samplers"][0]["output"].get<int>());
  ASSERT_EQ(out.size(), static_cast<size_t>(T * 52));
  EXPECT_TRUE(torch::equal(torch::from_blob(out.data(), {T, 52}), w));

  PN_EXPECT_THROW_WITH(parse_glb(glb.substr(0, glb.size() - 4), "cut.glb"), FormatError, "cut.glb@8");
  PN_EXPECT_THROW_WITH(encode_glb(rig, torch::zeros({3, 51})), DataError, "[T, 52]");
}

TEST(Png, RoundTripsAndTheFontDraws) {
  Image img(37, 11, 10, 20, 30);
  draw_text(img, 1, 2, "Ab9?", 1, 255, 255, 0);
  EXPECT_EQ(img.pixel(1, 2)[0], 10);   // 'A' starts with a blank corner
  EXPECT_EQ(img.pixel(2, 2)[0], 255);  // and its top bar
  Image back = decode_png(encode_png(img), "t.png");
  EXPECT_EQ(back.width, 37);
  EXPECT_EQ(back.rgb, img.rgb);
  EXPECT_EQ(text_width("abc", 2), 34);
  PN_EXPECT_THROW_WITH(decode_png("nope", "x.png"), FormatError, "x.png");
}

TEST(Render, JawOpenChangesPixelsAndRenderingIsDeterministic) {
  if (!test_export_detail::osmesa_available()) PN_SKIP_MISSING_DEPENDENCY("OSMesa not installed");
  const BlendshapeRig& rig = small_rig();
  torch::Tensor w = torch::zeros({2, 52});
  w[1][arkit_index("jawOpen")] = 1;
  torch::Tensor v = rig.apply(w);
  MeshRenderer renderer(rig.faces(), rig_framing(rig), 96, 96);
  Image closed = renderer.render(v[0]), open = renderer.render(v[1]), again = renderer.render(v[0]);
  EXPECT_EQ(closed.rgb, again.rgb);
  // The head is drawn (not just background) ...
  EXPECT_GT(
      test_export_detail::changed_share(closed, Image(96, 96, closed.rgb[0], closed.rgb[1], closed.rgb[2])),
      0.2);
  // ... and opening the jaw changes part of the face, not the whole frame.
  const double share = test_export_detail::changed_share(closed, open);
  EXPECT_GT(share, 0.01);
  EXPECT_LT(share, 0.5);
  EXPECT_EQ(triangulate_faces(torch::tensor({{0, 1, 2, 3}, {0, 2, 3, -1}}, torch::kInt64)).size(0), 3);
}

TEST(Export, WritesEveryFormatAndReadsBack) {
  const BlendshapeRig& rig = small_rig();
  G2pResult timing = text_to_phones("Bob met me.");
  const int64_t T = 20;
  torch::Tensor w = test_export_detail::random_weights(rig, T, 2);
  AnimationExport anim;
  anim.deltas = rig.deltas(w);
  anim.timing = timing;
  ExportOptions options;
  options.formats = parse_export_formats("npy,obj,ply,csv,wav,glb");
  test::TempDir dir("export");
  ExportReport rep = export_animation(dir.path().string(), rig, anim, options);
  EXPECT_EQ(rep.frames, T);
  EXPECT_TRUE(rep.solved);
  EXPECT_LT(rep.solve.relative_error, 0.05);
  for (const char* f :
       {"deltas.npy", "vertices.npy", "faces.npy", "mask.npy", "framing.npy", "obj/frame_00019.obj",
        "ply/frame_00000.ply", "arkit.csv", "speech.wav", "animation.glb", "phones.TextGrid"}) {
    EXPECT_TRUE(std::filesystem::exists(dir.file(f))) << f;
  }
  // The CSV reads back through the LLF reader: 30 fps, T rows, the solved weights.
  LlfTake take = parse_llf_csv(test::read_file(dir.file("arkit.csv")), "arkit.csv");
  EXPECT_EQ(take.weights.size(0), T);
  EXPECT_NEAR(take.fps, 30.0, 1e-6);
  EXPECT_LT((rig.deltas(take.weights) - anim.deltas).abs().max().item<float>(),
            0.1f * anim.deltas.abs().max().item<float>());
  // The speech lasts exactly T frames.
  Audio audio = read_wav(dir.file("speech.wav"));
  EXPECT_EQ(audio.samples.size(1), std::lround(T * audio.sample_rate / 30.0));
  // Render input from the directory equals the rig applied to the weights.
  RenderInput in = load_render_input(dir.path().string(), nullptr);
  EXPECT_TRUE(torch::allclose(in.track.vertices, rig.apply(w), 1e-5, 1e-5));
  EXPECT_EQ(in.track.framing.size(0), rig_framing_indices(rig).size(0));
  EXPECT_FALSE(in.phones.empty());
  EXPECT_FALSE(in.wav.empty());
  // With explicit weights the CSV is exact.
  anim.weights = w;
  options.formats = {"csv"};
  export_animation(dir.path().string(), rig, anim, options);
  EXPECT_TRUE(torch::equal(read_llf_csv(dir.file("arkit.csv")).weights, w));

  PN_EXPECT_THROW_WITH(parse_export_formats("npy,gif"), DataError, "'gif'");
  anim.timing = {};
  options.formats = {"wav"};
  PN_EXPECT_THROW_WITH(export_animation(dir.path().string(), rig, anim, options), DataError, "phone timing");
  // NaN motion (a NaN temperature, a corrupt checkpoint) is refused before the first file.
  test::TempDir nan_dir("export_nan");
  anim.weights = torch::Tensor();
  anim.deltas = anim.deltas.clone();
  anim.deltas[1][4] = std::numeric_limits<float>::quiet_NaN();
  options.formats = {"npy", "csv"};
  PN_EXPECT_THROW_WITH(export_animation(nan_dir.file("out"), rig, anim, options), DataError,
                       "holds 1 non-finite value(s)");
  EXPECT_FALSE(std::filesystem::exists(nan_dir.file("out")));
}

// Outputs appear complete or not at all: a new export replaces an earlier one whole (no stale
// 155-frame video beside a new 21-frame deltas.npy), a failed one leaves the earlier one as it was
// and no partial folder, and a folder holding other files is refused before any work.
TEST(Export, StagedDirReplacesWholeOrNotAtAll) {
  test::TempDir dir("staged");
  const std::string out = dir.file("S01");
  std::filesystem::create_directories(out + "/obj");
  test::write_file(out + "/video.mp4", "old video");
  test::write_file(out + "/deltas.npy", "old deltas");
  {
    StagedDir staged(out);
    EXPECT_NE(staged.path(), out);
    test::write_file(staged.path() + "/deltas.npy", "new deltas");
    EXPECT_EQ(staged.final_path(staged.path() + "/deltas.npy"), out + "/deltas.npy");
    EXPECT_EQ(test::read_file(out + "/video.mp4"), "old video");  // nothing visible before commit
    staged.commit();
  }
  EXPECT_EQ(test::read_file(out + "/deltas.npy"), "new deltas");
  EXPECT_FALSE(std::filesystem::exists(out + "/video.mp4"));  // the earlier export is gone whole
  std::string partial;
  {
    StagedDir failing(out);
    partial = failing.path();
    test::write_file(failing.path() + "/deltas.npy", "half");
  }  // no commit: an error happened
  EXPECT_FALSE(std::filesystem::exists(partial));
  EXPECT_EQ(test::read_file(out + "/deltas.npy"), "new deltas");
  EXPECT_TRUE(std::filesystem::exists(out + "/.phonemenet-export"));  // what makes it replaceable
  test::write_file(out + "/thesis.tex", "not ours");
  PN_EXPECT_THROW_WITH(StagedDir{out}, DataError, "thesis.tex', which is not part of an export");
  PN_EXPECT_THROW_WITH(StagedDir{"."}, DataError, "give a folder of its own");
  EXPECT_EQ(test::read_file(out + "/thesis.tex"), "not ours");
  // A folder of the user's own files that happen to have an export's names (no marker, no motion),
  // and an obj/ folder of the user's meshes, are never replaced.
  const std::string mine = dir.file("mine");
  std::filesystem::create_directories(mine + "/obj");
  test::write_file(mine + "/speech.wav", "my recording");
  PN_EXPECT_THROW_WITH(StagedDir{mine}, DataError, "no deltas.npy/vertices.npy, so it may be yours");
  test::write_file(mine + "/deltas.npy", "x");
  test::write_file(mine + "/obj/head.obj", "my mesh");
  PN_EXPECT_THROW_WITH(StagedDir{mine}, DataError, "head.obj', which is not part of an export");
  // Something added to the folder while the export ran stops the commit; nothing is lost.
  std::filesystem::remove(out + "/thesis.tex");
  StagedDir late(out);
  test::write_file(out + "/notes.txt", "added meanwhile");
  PN_EXPECT_THROW_WITH(late.commit(), DataError, "notes.txt");
  EXPECT_EQ(test::read_file(out + "/notes.txt"), "added meanwhile");
  EXPECT_TRUE(late.contains(out + "/speech.wav"));
  EXPECT_FALSE(late.contains(dir.file("S01x/speech.wav")));
}

TEST(Export, RetimeMatchesTheFrameCount) {
  G2pResult timing = text_to_phones("Hello world.");
  for (int64_t T : {int64_t{5}, int64_t{40}, int64_t{200}}) {
    G2pResult r = retime_to_frames(timing, T, 30);
    int64_t sum = 0;
    for (int64_t f : r.frames) sum += f;
    EXPECT_EQ(sum, T);
    EXPECT_DOUBLE_EQ(r.phones.back().end, T / 30.0);
    EXPECT_EQ(r.phones.front().start, 0.0);
  }
}

// A video appears complete or not at all: an ffmpeg that dies half-way (here a stand-in that
// writes a partial file and exits 1, as a killed one finalising a short file would) leaves neither
// the target nor its partial file.
TEST(Render, AFailedEncodeLeavesNoVideo) {
  if (!test_export_detail::osmesa_available()) PN_SKIP_MISSING_DEPENDENCY("OSMesa not installed");
  const BlendshapeRig& rig = small_rig();
  test::TempDir dir("render_fail");
  const std::string fake = dir.file("ffmpeg");
  test::write_file(
      fake,
      "#!/bin/sh\nfor a; do last=$a; done\nhead -c 1000 > /dev/null\necho partial > \"$last\"\nexit 1\n");
  std::filesystem::permissions(fake, std::filesystem::perms::owner_all);
  RenderTrack t;
  t.vertices = rig.apply(test_export_detail::random_weights(rig, 20, 3));
  t.faces = rig.faces();
  t.label = "x";
  RenderOptions o;
  o.width = o.height = 64;
  o.ffmpeg = fake;
  PN_EXPECT_THROW_WITH(render_video({t}, dir.file("v.mp4"), "", {}, o), DataError, "ffmpeg failed writing");
  EXPECT_FALSE(std::filesystem::exists(dir.file("v.mp4")));
  for (const auto& e : std::filesystem::directory_iterator(dir.path()))
    EXPECT_EQ(e.path().filename().string().find("partial"), std::string::npos) << e.path();
}

TEST(Render, VideoAndContactSheetThroughTheCli) {
  if (!test_export_detail::osmesa_available() || !test_export_detail::ffmpeg_available()) {
    PN_SKIP_MISSING_DEPENDENCY("OSMesa or ffmpeg not installed");
  }
  const BlendshapeRig& rig = small_rig();
  test::TempDir dir("render");
  AnimationExport anim;
  anim.deltas = rig.deltas(test_export_detail::random_weights(rig, 6, 7));
  anim.timing = text_to_phones("Pa.");
  ExportOptions options;
  options.formats = {"npy", "wav"};
  export_animation(dir.file("a"), rig, anim, options);
  test::CliResult r = test::run_cli({"render", dir.file("a"), dir.file("a"), "--label", "GT", "--label",
                                     "Pred", "--out", dir.file("v.mp4"), "--size", "64", "--keyframes", "3"});
  ASSERT_EQ(r.code, 0) << r.err;
  nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["frames"], 6);
  EXPECT_EQ(j["size"][0], 128);
  EXPECT_GT(std::filesystem::file_size(dir.file("v.mp4")), 100u);
  Image sheet = decode_png(test::read_file(dir.file("v_sheet.png")), "sheet");
  EXPECT_GT(sheet.height, 2 * 32);
  r = test::run_cli({"render", dir.file("missing"), "--out", dir.file("x.mp4")});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("neither an export directory"), std::string::npos) << r.err;
}

}  // namespace phonemenet
