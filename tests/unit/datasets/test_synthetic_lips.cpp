// Synthetic corpus realism (issue 18): lip geometry on the procedural and ICT rigs, mouthClose <= jawOpen,
// blink / brow / gaze events, capture defects, frame rate and the single-subject mesh formats.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <filesystem>

#include "datasets/rig.h"
#include "datasets/synthetic/articulation.h"
#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/text/phones.h"
#include "tests/support.h"

namespace phonemenet {

namespace test_synthetic_lips_detail {

int shape(const char* n) {
  return arkit_index(n);
}

/// Inner-lip gap (cm) of every frame: y(upper inner lip) - y(lower inner lip), the rig applied linearly.
struct LipGap {
  double rest = 0;
  torch::Tensor per_weight;  // [52] float64
  torch::Tensor operator()(const torch::Tensor& w) const {
    return rest + torch::mv(w.to(torch::kFloat64), per_weight);
  }
};

LipGap lip_gap_of(const BlendshapeRig& rig, int64_t upper, int64_t lower) {
  auto masked = [&](int64_t v) {
    auto hits = (rig.mask() == v).nonzero();
    EXPECT_EQ(hits.size(0), 1) << "vertex " << v << " is not animated";
    return hits[0][0].item<int64_t>();
  };
  const int64_t mu = masked(upper), ml = masked(lower);
  LipGap g;
  g.rest = (rig.neutral()[upper][1] - rig.neutral()[lower][1]).item<double>();
  g.per_weight = (rig.basis().select(1, mu * 3 + 1) - rig.basis().select(1, ml * 3 + 1)).to(torch::kFloat64);
  return g;
}

/// The procedural rig's inner-lip pair: the two copies of the mouth-slit vertex nearest the midline
/// (the slit is cut by duplicating the lip-line vertices; the lower copy moves with the jaw).
LipGap procedural_lip_gap(const BlendshapeRig& rig) {
  const torch::Tensor lips_t = rig.region("lips");
  auto lips = lips_t.accessor<int64_t, 1>();
  auto n = rig.neutral().accessor<float, 2>();
  int64_t best_a = -1, best_b = -1;
  double best_x = 1e9;
  for (int64_t i = 0; i < lips_t.size(0); ++i) {
    for (int64_t j = i + 1; j < lips_t.size(0); ++j) {
      const int64_t a = lips[i], b = lips[j];
      const double d =
          std::abs(n[a][0] - n[b][0]) + std::abs(n[a][1] - n[b][1]) + std::abs(n[a][2] - n[b][2]);
      if (d < 1e-6 && std::abs(n[a][0]) < best_x) {
        best_x = std::abs(n[a][0]);
        best_a = a;
        best_b = b;
      }
    }
  }
  EXPECT_GE(best_a, 0) << "no duplicated slit vertex in the procedural rig's lips";
  torch::Tensor one = torch::zeros({1, kArkitCount});
  one[0][shape("jawOpen")] = 1;
  const torch::Tensor moved = rig.apply(one)[0];
  // The lower copy goes down with the jaw.
  if (moved[best_a][1].item<double>() < moved[best_b][1].item<double>()) std::swap(best_a, best_b);
  return lip_gap_of(rig, best_a, best_b);
}

/// ICT-FaceKit: landmarks 62 (upper inner lip) and 66 (lower inner lip) of vertex_indices.json.
LipGap ict_lip_gap(const BlendshapeRig& rig, const std::string& dir) {
  const auto j = nlohmann::json::parse(test::read_file(dir + "/vertex_indices.json"));
  const auto& lm = j.at("idx_to_landmark_verts");
  return lip_gap_of(rig, lm.at(62).get<int64_t>(), lm.at(66).get<int64_t>());
}

/// The utterances of the reference corpus (`--subjects 4 --sentences 20 --seed 11`), in memory.
struct Utt {
  synth::SynthUtterance u;
  std::string text;
};
const std::vector<Utt>& reference_corpus() {
  static const std::vector<Utt> utts = [] {
    synth::SynthOptions o;
    o.out = "unused";
    o.subjects = 4;
    o.sentences = 20;
    o.seed = 11;
    const synth::SynthPlan plan = synth::plan_corpus(o);
    std::vector<Utt> out;
    for (int i = 0; i < 4; ++i) {
      for (int j = 0; j < 20; ++j) {
        out.push_back(
            {synth::synthesize_utterance(plan.sentences[static_cast<size_t>(j)],
                                         plan.styles[static_cast<size_t>(i)], plan.utterance_seed(i, j)),
             plan.sentences[static_cast<size_t>(j)]});
      }
    }
    return out;
  }();
  return utts;
}

/// No frame puts the upper inner lip below the lower one by more than 1.5 mm, and every P/B/M reaches a
/// closed mouth (gap <= 2 mm) on some frame inside the phone.
void expect_lips_meet_but_never_cross(const LipGap& gap, const std::string& rig) {
  int64_t bilabials = 0;
  double worst = 1e9;
  for (const Utt& utt : reference_corpus()) {
    const torch::Tensor g = gap(utt.u.weights);
    worst = std::min(worst, g.min().item<double>());
    EXPECT_GE(g.min().item<double>(), -0.15) << rig << ": lips pass through each other in " << utt.text;
    const double fps = utt.u.timing.fps;
    for (const G2pPhone& p : utt.u.timing.timing.phones) {
      const std::string b = strip_stress(p.phone);
      if (b != "P" && b != "B" && b != "M") continue;
      ++bilabials;
      const int64_t f0 = static_cast<int64_t>(std::ceil(p.start * fps - 1e-9));
      const int64_t f1 = std::min<int64_t>(g.size(0), static_cast<int64_t>(std::ceil(p.end * fps - 1e-9)));
      ASSERT_LT(f0, f1) << p.phone << " at " << p.start << " spans no frame";
      const double closest = g.slice(0, f0, f1).min().item<double>();
      EXPECT_LE(closest, 0.2) << rig << ": " << p.phone << " at " << p.start << " s in '" << utt.text
                              << "' does not close the lips (gap " << closest << " cm)";
    }
  }
  EXPECT_GT(bilabials, 100);
  ::testing::Test::RecordProperty("min_gap_cm_" + rig, std::to_string(worst));
}

}  // namespace test_synthetic_lips_detail

using test_synthetic_lips_detail::shape;

TEST(SynthLips, ProceduralRigLipsMeetButNeverCross) {
  const BlendshapeRig rig = BlendshapeRig::procedural();
  test_synthetic_lips_detail::expect_lips_meet_but_never_cross(
      test_synthetic_lips_detail::procedural_lip_gap(rig), "procedural");
}

TEST(SynthLips, IctRigLipsMeetButNeverCross) {
  const std::string ict = test::ict_facekit_dir();
  if (ict.empty()) GTEST_SKIP() << "ICT-FaceKit not present";
  const BlendshapeRig rig = BlendshapeRig::from_ict_folder(ict);
  const auto gap = test_synthetic_lips_detail::ict_lip_gap(rig, ict);
  // The inner-lip gap model of the articulation (articulation.h, step 4) is this rig's.
  EXPECT_NEAR(gap.rest, 0.0763, 1e-3);
  EXPECT_NEAR(gap.per_weight[shape("jawOpen")].item<double>(), 3.276, 1e-2);
  EXPECT_NEAR(gap.per_weight[shape("mouthClose")].item<double>(), -3.894, 1e-2);
  test_synthetic_lips_detail::expect_lips_meet_but_never_cross(gap, "ict");
  // synth::inner_lip_gap is this rig's gap.
  const torch::Tensor w = test_synthetic_lips_detail::reference_corpus()[3].u.weights;
  EXPECT_LT((gap(w) - synth::inner_lip_gap(w)).abs().max().item<double>(), 0.01);
}

TEST(SynthLips, MouthCloseNeverExceedsJawAndFollowsIt) {
  std::vector<torch::Tensor> all;
  for (const auto& utt : test_synthetic_lips_detail::reference_corpus()) all.push_back(utt.u.weights);
  const torch::Tensor w = torch::cat(all);
  const torch::Tensor jaw = w.select(1, shape("jawOpen")), close = w.select(1, shape("mouthClose"));
  EXPECT_LE((close - jaw).max().item<float>(), 1e-6f);
  const torch::Tensor st = torch::stack({jaw, close}).to(torch::kFloat64);
  const double r = ((st[0] - st[0].mean()) * (st[1] - st[1].mean())).mean().item<double>() /
                   (st[0].std(false).item<double>() * st[1].std(false).item<double>());
  EXPECT_GT(r, 0.3) << "corr(jawOpen, mouthClose)";
  // Closures do not smear over the vowels next to them: the lips are apart at the vowels' centres.
  int64_t vowels = 0, shut = 0;
  for (const auto& utt : test_synthetic_lips_detail::reference_corpus()) {
    const auto& ph = utt.u.timing.timing.phones;
    auto a = utt.u.weights.accessor<float, 2>();
    for (size_t i = 1; i + 1 < ph.size(); ++i) {
      if (!is_vowel(ph[i].phone)) continue;
      auto bil = [](const std::string& p) {
        const std::string b = strip_stress(p);
        return b == "P" || b == "B" || b == "M";
      };
      if (!bil(ph[i - 1].phone) && !bil(ph[i + 1].phone)) continue;
      const int64_t f = std::min<int64_t>(utt.u.weights.size(0) - 1,
                                          std::lround(0.5 * (ph[i].start + ph[i].end) * utt.u.timing.fps));
      ++vowels;
      shut += a[f][shape("mouthClose")] >= a[f][shape("jawOpen")] - 0.02f;
    }
  }
  EXPECT_GT(vowels, 50);
  EXPECT_LT(static_cast<double>(shut) / static_cast<double>(vowels), 0.1) << shut << " of " << vowels;
}

TEST(SynthEvents, BlinksFollowTheSubjectsRate) {
  // A long silent take: the renewal process gives the subject's own rate, with spread intervals.
  synth::SubjectStyle style;
  const double fps = 30;
  const int64_t frames = static_cast<int64_t>(600 * fps);
  for (double rate : {8.0, 17.0}) {
    style.blink_rate = rate;
    synth::ArticulationOptions ao;
    ao.fps = fps;
    const torch::Tensor w =
        synth::articulate({{"sil", 0, 600}}, frames, style, 5, synth::default_viseme_table(), ao);
    auto a = w.accessor<float, 2>();
    std::vector<double> starts;
    bool armed = true;
    for (int64_t f = 0; f < frames; ++f) {
      const float b = a[f][shape("eyeBlinkLeft")];
      if (armed && b > 0.5f) {
        starts.push_back(static_cast<double>(f) / fps);
        armed = false;
      } else if (!armed && b < 0.3f) {
        armed = true;
      }
    }
    const double per_min = static_cast<double>(starts.size()) / 10.0;
    EXPECT_NEAR(per_min, rate, 0.2 * rate);
    std::vector<double> iv;
    for (size_t i = 1; i < starts.size(); ++i) iv.push_back(starts[i] - starts[i - 1]);
    const double lo = *std::min_element(iv.begin(), iv.end());
    const auto at_min = std::count_if(iv.begin(), iv.end(), [&](double x) { return x < lo + 0.05; });
    EXPECT_LT(static_cast<double>(at_min) / static_cast<double>(iv.size()), 0.1);
    std::sort(iv.begin(), iv.end());
    double mean = 0;
    for (double x : iv) mean += x / static_cast<double>(iv.size());
    EXPECT_GT(mean, iv[iv.size() / 2]) << "intervals are right-skewed (mean above median)";
  }
}

TEST(SynthEvents, BrowRaisesAreSparseAndGazeMoves) {
  double raises = 0, minutes = 0;
  double yaw_sd = 0;
  int takes = 0;
  for (const auto& utt : test_synthetic_lips_detail::reference_corpus()) {
    const torch::Tensor brow = utt.u.weights.select(1, shape("browInnerUp"));
    const double base = brow.median().item<double>();
    auto b = brow.accessor<float, 1>();
    bool armed = true;
    for (int64_t f = 0; f < brow.size(0); ++f) {
      if (armed && b[f] > base + 0.1) {
        raises += 1;
        armed = false;
      } else if (!armed && b[f] < base + 0.05) {
        armed = true;
      }
    }
    minutes += static_cast<double>(brow.size(0)) / utt.u.timing.fps / 60.0;
    ASSERT_EQ(utt.u.rotations.sizes(), (std::vector<int64_t>{utt.u.weights.size(0), 9}));
    EXPECT_TRUE(torch::allclose(utt.u.rotations.select(1, 3),
                                synth::kEyeYawPerWeight * (utt.u.weights.select(1, shape("eyeLookOutLeft")) -
                                                           utt.u.weights.select(1, shape("eyeLookInLeft")))));
    yaw_sd += utt.u.rotations.select(1, 3).std().item<double>();
    ++takes;
  }
  EXPECT_GT(raises / minutes, 1.0);
  EXPECT_LT(raises / minutes, 15.0);
  EXPECT_GT(yaw_sd / takes, 0.03);
}

TEST(SynthDefects, CaptureDefectsAreDrawnAndOffByDefault) {
  const synth::SynthUtterance u =
      synth::synthesize_utterance("Bob bought a pale blue map.", synth::sample_subject_style("S", 3), 4);
  torch::Tensor w = u.weights.clone();
  w.slice(0, 10, 14).select(1, shape("eyeBlinkLeft")).fill_(1.0f);  // a closed lid to overshoot
  const std::string clean = encode_llf_csv(w, 60, u.rotations);
  int64_t loss = 0, dropped = 0, above = 0;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    const synth::CaptureDefects d = synth::add_capture_defects(clean, seed);
    EXPECT_EQ(d.csv, synth::add_capture_defects(clean, seed).csv);  // deterministic
    const auto lines = split_lines(d.csv);
    int64_t rows = 0, lost_rows = 0;
    for (size_t i = 1; i < lines.size(); ++i) {
      if (lines[i].empty()) continue;
      ++rows;
      const auto cells = split(lines[i], ',');
      if (cells.size() == 2) {  // tracking loss, as Live Link Face writes it: "timecode,0"
        EXPECT_EQ(cells[1], "0");
        ++lost_rows;
        continue;
      }
      ASSERT_EQ(cells.size(), 63u);
      for (size_t c = 2; c < 54; ++c) EXPECT_LE(std::stod(cells[c]), 1.06);  // ARKit-like overshoot
    }
    EXPECT_EQ(rows, u.weights.size(0) - d.dropped_frames);
    EXPECT_EQ(lost_rows, d.tracking_loss_rows);
    loss += d.tracking_loss_rows;
    dropped += d.dropped_frames;
    above += d.values_above_one;
  }
  EXPECT_GT(loss, 0);
  EXPECT_GT(dropped, 0);
  EXPECT_GT(above, 0);
  // A clean default corpus: exact read-back (the defects corpus is checked by the captures reader's tests).
  test::TempDir dir("synth_defects");
  synth::SynthOptions o;
  o.out = dir.file("c");
  o.subjects = 1;
  o.sentences = 2;
  o.audio = false;
  o.progress = false;
  synth::synthesize_corpus(o);
  EXPECT_FALSE(YAML::LoadFile(dir.file("c/corpus.yaml"))["defects"].as<bool>());
  o.out = dir.file("d");
  o.defects = true;
  synth::synthesize_corpus(o);
  EXPECT_TRUE(YAML::LoadFile(dir.file("d/corpus.yaml"))["defects"].as<bool>());
  EXPECT_NE(test::read_file(dir.file("c/subjects/S01/sent_0001.csv")),
            test::read_file(dir.file("d/subjects/S01/sent_0001.csv")));
}

TEST(SynthCorpus, ThirtyHertzTakesOnASixtyFpsTimecode) {
  test::TempDir dir("synth_rate");
  synth::SynthOptions o;
  o.out = dir.file("c");
  o.subjects = 1;
  o.sentences = 1;
  o.audio = false;
  o.progress = false;
  o.fps = 30;
  synth::synthesize_corpus(o);
  const LlfTake take = read_llf_csv(dir.file("c/subjects/S01/sent_0001.csv"));
  EXPECT_EQ(take.fps, 30);
  const synth::SynthPlan plan = synth::plan_corpus(o);
  const synth::SynthUtterance u =
      synth::synthesize_utterance(plan.sentences[0], plan.styles[0], plan.utterance_seed(0, 0), 30);
  EXPECT_TRUE(torch::equal(take.weights, u.weights));
  ASSERT_TRUE(take.rotations.defined());
  EXPECT_TRUE(torch::equal(take.rotations, u.rotations));
  EXPECT_EQ(YAML::LoadFile(dir.file("c/corpus.yaml"))["fps"].as<double>(), 30);
  auto bad = test::run_cli({"data", "synth", "--out", dir.file("e"), "--rate", "25", "--no-audio"});
  EXPECT_EQ(bad.code, 2);
}

TEST(SynthCorpus, SingleSubjectMeshFormats) {
  namespace fs = std::filesystem;
  test::TempDir dir("synth_single_fmt");
  synth::SynthOptions o;
  o.out = dir.file("npy");
  o.kind = synth::CorpusKind::kSingle;
  o.subjects = 1;
  o.sentences = 1;
  o.audio = false;
  o.progress = false;
  const synth::SynthSummary s = synth::synthesize_corpus(o);
  const torch::Tensor frames = read_npy(dir.file("npy/sent_0001.npy"));
  const BlendshapeRig rig = BlendshapeRig::procedural();
  ASSERT_EQ(frames.sizes(), (std::vector<int64_t>{s.frames, rig.num_vertices(), 3}));
  EXPECT_FALSE(fs::exists(dir.file("npy/sent_0001")));
  o.out = dir.file("ply");
  o.mesh_format = "ply";
  synth::synthesize_corpus(o);
  EXPECT_TRUE(fs::exists(dir.file("ply/sent_0001/frame_00000.ply")));
  o.mesh_format = "fbx";
  PN_EXPECT_THROW_WITH(synth::synthesize_corpus(o), ConfigError, "--mesh-format must be npy, obj or ply");
}

}  // namespace phonemenet
