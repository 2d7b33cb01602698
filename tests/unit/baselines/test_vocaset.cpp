// VOCASET as FaceFormer and CodeTalker preprocess it, end to end on a generated replica of its layout:
//
//   DIR/vertices_npy/<subject>_<sentence>.npy   [F, 5023 * 3] float32 at 60 fps, absolute positions
//   DIR/wav/<subject>_<sentence>.wav            the sentence's speech
//   DIR/templates.pkl                           {subject: [5023, 3] float64}, pickled by Python 2
//   DIR/transcripts/<subject>_<sentence>.txt    (ours: VOCASET's sentences have no TextGrids)
//
// scripts/convert_vocaset_templates.py turns templates.pkl into templates/<subject>.npy; the corpus
// prepares (full mesh, no face mask, per-subject templates, alignments derived from the audio); a
// converted CodeTalker stage-1 checkpoint (the twin, CodeTalker's key names) is the frozen stage 1 of
// PhonemeNet and of the CodeTalker baseline.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/text/speech.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"
#include "phonemenet/train/speech_family.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

std::string python() {
  return test::env_or("PHONEMENET_PYTHON", "/usr/bin/python3");
}
std::string source_dir() {
  return test::env_or("PHONEMENET_SOURCE_DIR", test::test_data() + "/../..");
}
int run_python(const std::string& args, const std::string& log) {
  if (!fs::exists(python())) return -1;
  const int rc = std::system((python() + " " + args + " > " + log + " 2>&1").c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}

constexpr int64_t kVertices = 5023;

TEST(Vocaset, ReplicaConvertsPreparesAndTrainsOnAConvertedStage1) {
  test::TempDir dir("vocaset");
  const fs::path root = dir.path() / "vocaset";
  fs::create_directories(root / "vertices_npy");
  fs::create_directories(root / "wav");
  fs::create_directories(root / "transcripts");
  const std::vector<std::string> subjects = {"FaceTalk_170725_00137_TA", "FaceTalk_170728_03272_TA"};
  const std::vector<std::string> sentences = {"The birch canoe slid on the smooth planks.",
                                              "Glue the sheet to the dark blue background.",
                                              "It's easy to tell the depth of a well."};
  torch::manual_seed(3);
  std::string pkl_args;
  for (size_t s = 0; s < subjects.size(); ++s) {
    const torch::Tensor tpl = torch::randn({kVertices, 3}) * 0.05;
    write_npy(dir.file(subjects[s] + "_tpl.npy"), tpl);
    pkl_args += " " + subjects[s] + "=" + dir.file(subjects[s] + "_tpl.npy");
    for (size_t k = 0; k < sentences.size(); ++k) {
      const std::string stem = subjects[s] + "_sentence0" + std::to_string(k + 1);
      const SpokenText spoken = speak_text(sentences[k], s == 0 ? "rms" : "slt");
      write_wav((root / "wav" / (stem + ".wav")).string(), spoken.audio);
      test::write_file((root / "transcripts" / (stem + ".txt")).string(), sentences[k] + "\n");
      // 60 fps absolute positions: the template, the lower half opening with the speech envelope.
      const auto frames = static_cast<int64_t>(std::llround(spoken.timing.total_seconds * 60));
      const torch::Tensor env = torch::rand({frames, 1, 1}) * 0.01;
      const torch::Tensor lower = (tpl.select(1, 1) < 0).to(torch::kFloat32).view({1, kVertices, 1});
      const torch::Tensor v =
          tpl.unsqueeze(0) + env * lower * torch::tensor({0.0f, -1.0f, 0.2f}).view({1, 1, 3});
      write_npy((root / "vertices_npy" / (stem + ".npy")).string(),
                v.reshape({frames, kVertices * 3}).contiguous());
    }
  }
  const std::string maker = source_dir() + "/tests/reference/make_templates_pkl.py";
  const std::string convert = source_dir() + "/scripts/convert_vocaset_templates.py";
  const int made =
      run_python(maker + " " + (root / "templates.pkl").string() + pkl_args, dir.file("pkl.log"));
  if (made == -1 || made == 77) PN_SKIP_MISSING_DEPENDENCY(python() << " with numpy is not available");
  ASSERT_EQ(made, 0) << test::read_file(dir.file("pkl.log"));

  // The converter: templates/<subject>.npy, float32 [5023, 3], equal to the pickled arrays.
  ASSERT_EQ(run_python(convert + " " + (root / "templates.pkl").string(), dir.file("conv.log")), 0)
      << test::read_file(dir.file("conv.log"));
  for (const auto& s : subjects) {
    const torch::Tensor t = read_npy((root / "templates" / (s + ".npy")).string());
    EXPECT_EQ(t.sizes(), (std::vector<int64_t>{kVertices, 3}));
    EXPECT_EQ(t.scalar_type(), torch::kFloat32);
    EXPECT_TRUE(torch::allclose(t, read_npy(dir.file(s + "_tpl.npy")).to(torch::kFloat32)));
  }
  // Its refusals: existing files, a list, a [V, 2] subject, not a pickle.
  EXPECT_EQ(run_python(convert + " " + (root / "templates.pkl").string(), dir.file("again.log")), 1);
  EXPECT_NE(test::read_file(dir.file("again.log")).find("exists (2 of 2); pass --force"), std::string::npos);
  ASSERT_EQ(run_python(maker + " " + dir.file("list.pkl") + " --list", dir.file("l.log")), 0);
  EXPECT_EQ(run_python(convert + " " + dir.file("list.pkl") + " --out " + dir.file("o1"), dir.file("l2.log")),
            1);
  EXPECT_NE(test::read_file(dir.file("l2.log")).find("expected a dict subject -> vertices [V, 3], got list"),
            std::string::npos);
  ASSERT_EQ(run_python(maker + " " + dir.file("flat.pkl") + " --flat X=" + dir.file(subjects[0] + "_tpl.npy"),
                       dir.file("f.log")),
            0);
  EXPECT_EQ(run_python(convert + " " + dir.file("flat.pkl") + " --out " + dir.file("o2"), dir.file("f2.log")),
            1);
  EXPECT_NE(
      test::read_file(dir.file("f2.log")).find("subject 'X': expected vertices [V, 3], got shape [5023, 2]"),
      std::string::npos);
  EXPECT_FALSE(fs::exists(dir.file("o2/X.npy")));

  // A converted CodeTalker stage-1 checkpoint for 5,023 vertices (small sizes: CPU test time).
  write_safetensors(dir.file("in.safetensors"), {{"deltas", torch::randn({1, 4, kVertices * 3}) * 0.01}});
  const int rc =
      run_python(source_dir() + "/tests/reference/codetalker_twin.py make-ckpt --compat --vertices 5023 " +
                     "--hidden 32 --layers 1 --heads 4 --mlp 48 --fqn 4 --n-embed 16 --out " +
                     dir.file("stage1.pth.tar") + " --inputs " + dir.file("in.safetensors") + " --expected " +
                     dir.file("twin.safetensors"),
                 dir.file("twin.log"));
  if (rc == 77) PN_SKIP_MISSING_DEPENDENCY(python() << " with torch is not available");
  ASSERT_EQ(rc, 0) << test::read_file(dir.file("twin.log"));
  ASSERT_EQ(run_python(source_dir() + "/scripts/convert_codetalker.py " + dir.file("stage1.pth.tar") + " " +
                           dir.file("stage1.safetensors") + " --heads 4",
                       dir.file("ct.log")),
            0)
      << test::read_file(dir.file("ct.log"));

  const std::string yaml =
      R"(
data: {root: )" +
      root.string() + R"(, format: vocaset, alignments: auto, max_frames: 60, split_ratios: [0.67, 0.33, 0.0]}
model:
  mode: multi
  text_encoder: {d_model: 16, layers: 1, heads: 2, ffn: 32}
  vqvae: {hidden: 32, layers: 1, heads: 4, mlp: 48, face_quan_num: 4, n_embed: 16, dropout: 0.0,
          codetalker_compat: true, weights: )" +
      dir.file("stage1.safetensors") + R"(}
  frontend: {channels: 16, conv_layers: 1, dropout: 0.0}
  codetalker: {d_model: 16, layers: 1, heads: 4, dropout: 0.0}
train:
  phonemenet: {epochs: 1, max_steps: 2, val_every: 1}
  codetalker: {epochs: 1, max_steps: 2, val_every: 1}
run: {dir: )" +
      dir.file("run") + R"(, seed: 0, threads: 1}
)";
  const ExperimentConfig cfg = experiment_from_source(load_config_string(yaml, "vocaset.yaml"));
  const PrepareResult prepared =
      prepare_corpus(cfg.data, corpus_cache_path(cfg.data, cfg.run.dir), vertex_layout_for(cfg.data));
  const PreparedCorpus& pc = prepared.corpus;
  EXPECT_EQ(pc.subjects, subjects);
  EXPECT_EQ(pc.utterances, 6);
  EXPECT_EQ(pc.motion_kind, "deltas");
  ASSERT_FALSE(pc.samples.empty());
  EXPECT_EQ(pc.samples[0].deltas.size(1), kVertices * 3);  // every vertex: no mask
  EXPECT_FALSE(pc.samples[0].phones.empty());              // aligned from wav/ + transcripts/
  EXPECT_EQ(corpus_summary_json(pc)["alignments"]["derived"], 6);

  TrainRunOptions o;
  o.progress = false;
  o.handle_signals = false;
  o.stage = "phonemenet";
  train_experiment(cfg, o, false);
  const LoadedRun pn = load_run(dir.file("run"));
  // No rig with lips for the FLAME mesh here: the default generated-LVE selection falls back to the
  // loss, recorded in run.json; asking for it explicitly is refused, naming the way out.
  EXPECT_EQ(pn.info["select"], "loss");
  EXPECT_NE(pn.info["select_fallback"].get<std::string>().find("5023 vertices"), std::string::npos);
  {
    ExperimentConfig asked = cfg;
    asked.train.stage("phonemenet").select_given = true;
    asked.run.dir = dir.file("run_asked");
    PN_EXPECT_THROW_WITH(train_experiment(asked, o, false), DataError,
                         "train.phonemenet.select: generated_lve");
  }
  EXPECT_EQ(pn.info["vqvae_weights"], dir.file("stage1.safetensors"));
  EXPECT_EQ(pn.info["vertices"], kVertices);
  const SafetensorsFile file = read_safetensors(dir.file("stage1.safetensors"));
  for (const auto& [name, t] : named_tensors(*pn.model->vqvae)) {
    const torch::Tensor* stored = file.find(name);
    ASSERT_NE(stored, nullptr) << name;
    EXPECT_TRUE(torch::equal(t, *stored)) << name << " changed: stage 1 must stay frozen";
  }
  const test::CliResult syn =
      test::run_cli({"synthesize", "--run", dir.file("run"), "--text", "The birch canoe.", "--subject",
                     subjects[1], "--out", dir.file("out")});
  ASSERT_EQ(syn.code, 0) << syn.err;
  {  // on the chosen subject's own template: vertices = template + deltas
    const torch::Tensor verts = read_npy(dir.file("out/vertices.npy"));
    const torch::Tensor deltas = read_npy(dir.file("out/deltas.npy"));
    ASSERT_EQ(verts.size(0), deltas.size(0));
    const torch::Tensor tpl = read_npy((root / "templates" / (subjects[1] + ".npy")).string());
    EXPECT_TRUE(torch::allclose(
        verts.reshape({verts.size(0), kVertices, 3}) - deltas.reshape({deltas.size(0), kVertices, 3}),
        tpl.unsqueeze(0).expand({verts.size(0), kVertices, 3}), 1e-5, 1e-6));
  }

  o.stage = "codetalker";
  train_experiment(cfg, o, false);
  const LoadedSpeechRun ct = load_speech_run(dir.file("run"));
  EXPECT_EQ(ct.family, "codetalker");
  const torch::Tensor y = ct.predict(torch::randn({16000}), 30, 0);
  EXPECT_EQ(y.size(0), 30);
  EXPECT_EQ(y.numel() / 30, kVertices * 3);
}

}  // namespace
}  // namespace phonemenet
