// Pretraining the phoneme encoder (issue 29): the pitch and energy targets, the FastSpeech 2 model, the
// probe, the config's errors, and `pretrain encoder` at the tiny scale end to end: its encoder loads
// into model.text_encoder.weights bit for bit and frozen.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>

#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/modules/fastspeech2.h"
#include "phonemenet/modules/phonemenet.h"
#include "phonemenet/modules/weights.h"
#include "phonemenet/text/speech.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/pretrain_encoder.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

using test::CliResult;
using test::run_cli;
using test::TempDir;

std::string experiments(const std::string& file) {
  return test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments/" + file;
}

torch::Tensor tone(double hz, double seconds, bool harmonics) {
  const int64_t n = static_cast<int64_t>(seconds * 16000);
  const torch::Tensor t = torch::arange(n, torch::kDouble) / 16000.0;
  torch::Tensor x = torch::sin(2 * M_PI * hz * t);
  if (harmonics)  // a buzz: the fundamental weaker than its harmonics (octave-error bait)
    for (int k = 2; k <= 6; ++k) x = x + 1.5 / k * torch::sin(2 * M_PI * hz * k * t + 0.3 * k);
  return (0.3 * x / x.abs().max()).to(torch::kFloat);
}

double median_voiced(const PitchTrack& p) {
  const torch::Tensor v = p.f0.index({p.voiced});
  return v.numel() == 0 ? 0.0 : v.median().item<double>();
}

TEST(Pitch, FindsTheFundamentalOfToneAndBuzz) {
  for (double hz : {80.0, 120.0, 200.0, 330.0}) {
    SCOPED_TRACE(hz);
    for (bool buzz : {false, true}) {
      const PitchTrack p = estimate_pitch(tone(hz, 0.5, buzz), 16000, 160);
      EXPECT_EQ(p.f0.size(0), 1 + 8000 / 160);
      // Every frame whose window lies inside the signal is voiced at the fundamental (±1 %).
      const torch::Tensor inner = p.voiced.narrow(0, 3, p.f0.size(0) - 6);
      EXPECT_TRUE(inner.all().item<bool>()) << "buzz " << buzz;
      EXPECT_NEAR(median_voiced(p), hz, hz * 0.01) << "buzz " << buzz;
      const torch::Tensor f = p.f0.narrow(0, 3, p.f0.size(0) - 6);
      EXPECT_LT((f - hz).abs().max().item<double>(), hz * 0.02) << "buzz " << buzz;
    }
  }
}

TEST(Pitch, SilenceAndNoiseAreUnvoiced) {
  const PitchTrack silent = estimate_pitch(torch::zeros({8000}), 16000, 160);
  EXPECT_FALSE(silent.voiced.any().item<bool>());
  torch::manual_seed(3);
  const PitchTrack noise = estimate_pitch(0.1 * torch::randn({16000}), 16000, 160);
  EXPECT_LT(noise.voiced.to(torch::kFloat).mean().item<double>(), 0.1);
}

TEST(Pitch, FliteVoicesHaveTheirRegister) {
  // A male and a female voice saying the same sentence: plausible medians, no octave jumps.
  const std::string text = "We were away a year ago, and now we are home again.";
  const PitchTrack male = estimate_pitch(speak_text(text, "rms").audio.samples.reshape({-1}), 16000, 160);
  const PitchTrack female = estimate_pitch(speak_text(text, "slt").audio.samples.reshape({-1}), 16000, 160);
  const double m = median_voiced(male), f = median_voiced(female);
  EXPECT_GT(m, 70);
  EXPECT_LT(m, 170);
  EXPECT_GT(f, 140);
  EXPECT_LT(f, 300);
  EXPECT_GT(f, 1.3 * m);
  for (const PitchTrack* p : {&male, &female}) {
    EXPECT_GT(p->voiced.to(torch::kFloat).mean().item<double>(), 0.4);
    // Adjacent voiced frames an octave apart (ratio > 1.6) are rare.
    const torch::Tensor both =
        p->voiced.narrow(0, 1, p->f0.size(0) - 1) & p->voiced.narrow(0, 0, p->f0.size(0) - 1);
    const torch::Tensor r =
        p->f0.narrow(0, 1, p->f0.size(0) - 1) / p->f0.narrow(0, 0, p->f0.size(0) - 1).clamp_min(1);
    const torch::Tensor jumps = both & (r.gt(1.6) | r.lt(1 / 1.6));
    EXPECT_LT(jumps.sum().item<int64_t>(), std::max<int64_t>(2, both.sum().item<int64_t>() / 50));
  }
}

TEST(Pitch, InterpolationAndPhoneMeans) {
  //   frame   0    1    2    3    4
  //   f0      0  100    0    0  400      (0 = unvoiced)
  //   log f0 = ln100 ln100 ... interpolated ... ln400
  PitchTrack p;
  p.f0 = torch::tensor({0.0f, 100.0f, 0.0f, 0.0f, 400.0f});
  p.voiced = p.f0.gt(0);
  const torch::Tensor l = interpolated_log_f0(p);
  const double a = std::log(100.0), b = std::log(400.0);
  EXPECT_NEAR(l[0].item<double>(), a, 1e-5);
  EXPECT_NEAR(l[2].item<double>(), a + (b - a) / 3, 1e-5);
  EXPECT_NEAR(l[3].item<double>(), a + 2 * (b - a) / 3, 1e-5);
  EXPECT_NEAR(l[4].item<double>(), b, 1e-5);
  // Phones of 2, 0 and 3 frames.
  const torch::Tensor means =
      phone_means(torch::tensor({1.0f, 3.0f, 2.0f, 2.0f, 5.0f}), torch::tensor({2L, 0L, 3L}));
  EXPECT_TRUE(torch::allclose(means, torch::tensor({2.0f, 0.0f, 3.0f})));
  EXPECT_NEAR(frame_log_energy(torch::full({1600}, 0.5f), 160, 400)[5].item<double>(), std::log(0.25), 1e-4);
}

TEST(FastSpeech2, LengthRegulatorRepeatsPhones) {
  // Item 0: phones a b c with 2, 0, 1 frames; item 1: phone d with 4 frames (then padding).
  const torch::Tensor x = torch::arange(1, 7, torch::kFloat).reshape({2, 3, 1});  // a=1 b=2 c=3 | d=4 5 6
  const torch::Tensor y = regulate_length(x, torch::tensor({{2L, 0L, 1L}, {4L, 0L, 0L}}));
  ASSERT_EQ(y.sizes(), (std::vector<int64_t>{2, 4, 1}));
  EXPECT_TRUE(
      torch::equal(y.squeeze(-1), torch::tensor({{1.0f, 1.0f, 3.0f, 0.0f}, {4.0f, 4.0f, 4.0f, 4.0f}})));
}

TEST(FastSpeech2, ShapesMasksAndTheEncoderNames) {
  TextEncoderOptions eo(42);
  eo.d_model(16).layers(1).heads(2).ffn_dim(32).dropout(0.0).duration_dropout(0.0);
  FastSpeech2 m(FastSpeech2Options(eo).voices(3).n_mels(10).decoder_layers(1).variance_dropout(0.0));
  m->eval();
  const torch::Tensor tokens = torch::tensor({{5L, 6L, 7L}, {8L, 9L, 0L}});
  const torch::Tensor frames = torch::tensor({{2L, 3L, 1L}, {1L, 1L, 0L}});
  const FastSpeech2Output o = m->forward(tokens, torch::tensor({3L, 2L}), frames, torch::tensor({0L, 2L}));
  EXPECT_EQ(o.mel.sizes(), (std::vector<int64_t>{2, 6, 10}));
  EXPECT_EQ(o.frame_mask.sum(1)[1].item<int64_t>(), 2);
  EXPECT_EQ(o.mel[1].narrow(0, 2, 4).abs().sum().item<double>(), 0.0);
  EXPECT_EQ(o.pitch[1][2].item<double>(), 0.0);
  // The encoder part has TextEncoder's own (SpeechBrain) names, so its file loads into PhonemeNet.
  const auto names = named_tensors(*m->text_encoder);
  ASSERT_FALSE(names.empty());
  EXPECT_EQ(names.front().first, "encPreNet.token_embedding.Embedding.weight");
  // Item 0 alone gives the same mel as in the batch (masks keep padding out).
  const FastSpeech2Output one =
      m->forward(tokens.narrow(0, 0, 1), torch::tensor({3L}), frames.narrow(0, 0, 1), torch::tensor({0L}));
  EXPECT_TRUE(torch::allclose(one.mel[0], o.mel[0], 1e-5, 1e-5));
  EXPECT_THROW(m->forward(tokens, torch::tensor({3L, 2L}), frames, torch::tensor({0L, 3L})), c10::Error);
  // Its encoder is the first thing it builds: seeded alike, a lone TextEncoder is the same random encoder
  // (the probes' baseline is the initialisation the pretraining started from).
  torch::manual_seed(11);
  FastSpeech2 a(FastSpeech2Options(eo).voices(2));
  torch::manual_seed(11);
  TextEncoder b(eo);
  const auto ta = named_tensors(*a->text_encoder), tb = named_tensors(*b);
  ASSERT_EQ(ta.size(), tb.size());
  for (size_t i = 0; i < ta.size(); ++i) EXPECT_TRUE(torch::equal(ta[i].second, tb[i].second)) << ta[i].first;
}

TEST(Probe, SeparableAndRandomLabels) {
  torch::manual_seed(0);
  const torch::Tensor labels = torch::arange(400, torch::kLong) % 4;
  const torch::Tensor centres = torch::randn({4, 8}) * 3;
  const torch::Tensor x = centres.index_select(0, labels) + 0.3 * torch::randn({400, 8});
  const torch::Tensor train = torch::arange(400) < 200;
  const ProbeScore s = linear_probe(x, labels, train);
  EXPECT_EQ(s.accuracy, 1.0);
  EXPECT_EQ(s.classes, 4);
  EXPECT_EQ(s.train_rows, 200);
  EXPECT_NEAR(s.majority, 0.25, 1e-9);
  const ProbeScore noise = linear_probe(torch::randn({400, 8}), labels, train);
  EXPECT_LT(noise.accuracy, 0.45);
}

TEST(PretrainConfig, ScalesAndClearErrors) {
  const std::string file = experiments("pretrain_encoder.yaml");
  const PretrainConfig small = load_pretrain_config(file, "small", {});
  const PretrainConfig tiny = load_pretrain_config(file, "tiny", {});
  EXPECT_EQ(small.model.encoder().d_model(), 64);
  EXPECT_EQ(tiny.model.encoder().d_model(), 16);
  EXPECT_EQ(tiny.voices, (std::vector<std::string>{"kal16", "slt"}));
  // The built-in source gives the small scale's sentences, distinct.
  const auto texts = synth::corpus_sentences(small.sentences, small.sentence_seed, *small.material);
  EXPECT_EQ(static_cast<int>(std::set<std::string>(texts.begin(), texts.end()).size()), small.sentences);
  // The small encoder has the sizes of the configs that load it (quickstart = scales/small.yaml).
  const ExperimentConfig quick = load_experiment(experiments("quickstart.yaml"), {});
  EXPECT_EQ(quick.model.text_encoder.options.d_model(), small.model.encoder().d_model());
  EXPECT_EQ(quick.model.text_encoder.options.layers(), small.model.encoder().layers());
  EXPECT_EQ(quick.model.text_encoder.options.ffn_dim(), small.model.encoder().ffn_dim());
  const ExperimentConfig tiny_exp = load_experiment(experiments("scales/tiny.yaml"), {});
  EXPECT_EQ(tiny_exp.model.text_encoder.options.d_model(), tiny.model.encoder().d_model());
  auto message = [&](const std::string& scale, const std::vector<std::string>& sets) {
    try {
      load_pretrain_config(file, scale, sets);
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  const std::string voice = message("tiny", {"pretrain.voices=[kal16, bob]"});
  EXPECT_NE(voice.find("pretrain.voices"), std::string::npos) << voice;
  EXPECT_NE(voice.find("'bob'"), std::string::npos) << voice;
  EXPECT_NE(voice.find("slt"), std::string::npos) << voice;  // lists the voices flite has
  const std::string none = message("tiny", {"pretrain.voices=[]"});
  EXPECT_NE(none.find("at least one"), std::string::npos) << none;
  const std::string empty = message("tiny", {"pretrain.sentences=0"});
  EXPECT_NE(empty.find("pretrain.sentences"), std::string::npos) << empty;
  const std::string scale = message("huge", {});
  EXPECT_NE(scale.find("'huge'"), std::string::npos) << scale;
  EXPECT_NE(scale.find("tiny, small, paper"), std::string::npos) << scale;
  const std::string key = message("tiny", {"model.decoder.layer=2"});
  EXPECT_NE(key.find("did you mean 'layers'"), std::string::npos) << key;
  // Sentence sources: a file with no sentence, a missing file, plain text lines.
  TempDir dir("pretrain_cfg");
  test::write_file(dir.file("empty.txt"), "# nothing here\n\n");
  const std::string empty_src = message("tiny", {"pretrain.sentence_source=" + dir.file("empty.txt")});
  EXPECT_NE(empty_src.find("empty sentence source"), std::string::npos) << empty_src;
  EXPECT_NE(empty_src.find("empty.txt"), std::string::npos) << empty_src;
  const std::string missing_src = message("tiny", {"pretrain.sentence_source=" + dir.file("nope.txt")});
  EXPECT_NE(missing_src.find("pretrain.sentence_source"), std::string::npos) << missing_src;
  test::write_file(dir.file("lines.txt"),
                   "One small step.\nTwo big ones.\n# a comment\nThree more.\nAnd four.\n");
  const PretrainConfig lines =
      load_pretrain_config(file, "tiny", {"pretrain.sentence_source=" + dir.file("lines.txt")});
  ASSERT_TRUE(lines.material);
  EXPECT_EQ(lines.material->sentences.size(), 4u);
  const std::string weights = message("tiny", {"model.text_encoder.weights=x.safetensors"});
  EXPECT_NE(weights.find("random weights"), std::string::npos) << weights;
}

TEST(PretrainEncoder, TinyRunWritesAnEncoderThatPhonemeNetLoadsFrozenBitForBit) {
  TempDir dir("pretrain");
  const std::string out = dir.file("enc");
  const CliResult r =
      run_cli({"--threads", "1", "pretrain", "encoder", "--config", experiments("pretrain_encoder.yaml"),
               "--scale", "tiny", "--out", out, "--no-progress"});
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* f :
       {"encoder.safetensors", "probe.json", "pretrain.json", "metrics.jsonl", "config.yaml", "run.json",
        "figures/mel.png", "figures/probe.png", "figures/loss.png", "checkpoints/best.pt"})
    EXPECT_TRUE(fs::is_regular_file(out + "/" + f)) << f;
  const nlohmann::json report = nlohmann::json::parse(test::read_file(out + "/pretrain.json"));
  EXPECT_EQ(report["data"]["utterances"].get<int64_t>(), 24);  // 12 sentences x 2 voices
  EXPECT_GT(report["data"]["voiced_fraction"].get<double>(), 0.3);
  const double first = report["train"]["first_val"].get<double>(),
               best = report["train"]["best_val"].get<double>();
  EXPECT_LT(best, first);  // the held-out loss fell
  for (const char* which : {"pretrained", "random"}) {
    for (const char* probe : {"identity", "previous", "next"}) {
      const double acc = report["probe"][which][probe]["accuracy"].get<double>();
      EXPECT_TRUE(acc >= 0 && acc <= 1) << which << " " << probe;
    }
    for (const char* probe : {"mel", "duration"}) {
      const double r2 = report["probe"][which][probe]["r2"].get<double>();
      EXPECT_TRUE(std::isfinite(r2) && r2 <= 1) << which << " " << probe;
    }
  }
  // `pretrain probe` on the same file gives the same probes (the same held-out speech and random init).
  const CliResult probe =
      run_cli({"--threads", "1", "pretrain", "probe", "--config", experiments("pretrain_encoder.yaml"),
               "--scale", "tiny", "--encoder", out + "/encoder.safetensors", "--out", dir.file("probe")});
  ASSERT_EQ(probe.code, 0) << probe.err;
  const nlohmann::json again_probe =
      nlohmann::json::parse(test::read_file(dir.file("probe") + "/probe.json"));
  for (const char* which : {"pretrained", "random"}) {
    EXPECT_EQ(again_probe[which]["next"], report["probe"][which]["next"]) << which;
    EXPECT_EQ(again_probe[which]["mel"], report["probe"][which]["mel"]) << which;
  }
  EXPECT_TRUE(fs::is_regular_file(dir.file("probe") + "/figures/probe.png"));
  const SafetensorsFile f = read_safetensors(out + "/encoder.safetensors");
  EXPECT_EQ(f.metadata.at("format"), "phonemenet-text-encoder");
  EXPECT_EQ(f.metadata.at("symbols"), "espnet");  // quickstart's table, which the tiny scale follows
  EXPECT_EQ(f.metadata.at("d_model"), "16");

  // --resume continues the finished run with more epochs (train.encoder.epochs may change on resume).
  const CliResult more = run_cli({"--threads", "1", "pretrain", "encoder", "--config",
                                  experiments("pretrain_encoder.yaml"), "--scale", "tiny", "--out", out,
                                  "--no-progress", "--resume", "--set", "train.encoder.epochs=3"});
  ASSERT_EQ(more.code, 0) << more.err;
  EXPECT_EQ(nlohmann::json::parse(test::read_file(out + "/pretrain.json"))["train"]["epochs"].get<int64_t>(),
            3);
  // Without --resume the folder is refused (it has checkpoints).
  const CliResult again = run_cli({"pretrain", "encoder", "--config", experiments("pretrain_encoder.yaml"),
                                   "--scale", "tiny", "--out", out, "--no-progress"});
  EXPECT_EQ(again.code, 1);
  EXPECT_NE(again.err.find("--resume"), std::string::npos) << again.err;

  // model.text_encoder.weights loads it (tiny scale's sizes), frozen, bit for bit.
  const SafetensorsFile g = read_safetensors(out + "/encoder.safetensors");
  const ExperimentConfig cfg = load_experiment(
      experiments("scales/tiny.yaml"), {"model.text_encoder.weights=" + out + "/encoder.safetensors"});
  EXPECT_TRUE(cfg.model.text_encoder.frozen);  // frozen by default with weights
  PhonemeNet net(phonemenet_options(cfg.model, 8, 1));
  const nlohmann::json info = load_text_encoder_weights(*net->text_encoder, cfg.model.text_encoder);
  EXPECT_EQ(info["metadata"]["format"], "phonemenet-text-encoder");
  EXPECT_TRUE(net->text_encoder->frozen());
  const auto loaded = named_tensors(*net->text_encoder);
  ASSERT_EQ(loaded.size(), g.tensors.size());
  for (size_t i = 0; i < loaded.size(); ++i) {
    EXPECT_EQ(loaded[i].first, g.tensors[i].first);
    EXPECT_TRUE(torch::equal(loaded[i].second, g.tensors[i].second)) << loaded[i].first;
    EXPECT_FALSE(loaded[i].second.requires_grad()) << loaded[i].first;
  }

  // Trained from scratch (no weights, not frozen): the encoder trains, PhonemeNet's duration predictor
  // stays frozen as PhonemeNet made it.
  {
    const ExperimentConfig scratch = load_experiment(experiments("scales/tiny.yaml"), {});
    PhonemeNet fresh(phonemenet_options(scratch.model, 8, 1));
    EXPECT_TRUE(load_text_encoder_weights(*fresh->text_encoder, scratch.model.text_encoder).is_null());
    for (const auto& p : fresh->text_encoder->encoder->parameters()) EXPECT_TRUE(p.requires_grad());
    for (const auto& p : fresh->text_encoder->duration_predictor->parameters())
      EXPECT_FALSE(p.requires_grad());
  }

  // `model summary` shows the encoder frozen with those weights.
  const CliResult summary =
      run_cli({"model", "summary", "--config", experiments("scales/tiny.yaml"), "--vertices", "8", "--set",
               "model.text_encoder.weights=" + out + "/encoder.safetensors"});
  ASSERT_EQ(summary.code, 0) << summary.err;
  const nlohmann::json sj = nlohmann::json::parse(summary.out);
  EXPECT_TRUE(sj["text_encoder"]["frozen"].get<bool>());
  EXPECT_EQ(sj["text_encoder"]["weights"]["file"], out + "/encoder.safetensors");
  bool found = false;
  for (const auto& c : sj["stage2"]["children"])
    if (c["name"] == "text_encoder") {
      found = true;
      EXPECT_EQ(c["trainable"].get<int64_t>(), 0);
      EXPECT_GT(c["frozen"].get<int64_t>(), 0);
    }
  EXPECT_TRUE(found);

  // The paper configs run as shipped: their pretrained encoder file need not exist for a summary (it
  // says the file is absent and what makes it); the counts are the model's.
  const CliResult paper =
      run_cli({"model", "summary", "--config", experiments("single_subject.yaml"), "--vertices", "8", "--set",
               "model.text_encoder.weights=" + out + "/absent.safetensors"});
  ASSERT_EQ(paper.code, 0) << paper.err;
  const nlohmann::json pj = nlohmann::json::parse(paper.out);
  EXPECT_FALSE(pj["text_encoder"]["weights"]["present"].get<bool>());
  EXPECT_NE(pj["text_encoder"]["weights"]["note"].get<std::string>().find("phonemenet pretrain encoder"),
            std::string::npos);
  EXPECT_NE(paper.err.find("absent.safetensors' is absent"), std::string::npos) << paper.err;

  // Weights of the wrong layout: the quickstart's (64-wide) encoder refuses the tiny file, naming both sizes.
  const CliResult wrong =
      run_cli({"model", "summary", "--config", experiments("quickstart.yaml"), "--vertices", "8", "--set",
               "model.text_encoder.weights=" + out + "/encoder.safetensors"});
  EXPECT_EQ(wrong.code, 1);
  EXPECT_NE(wrong.err.find("encoder.safetensors"), std::string::npos) << wrong.err;
  EXPECT_NE(wrong.err.find("shape"), std::string::npos) << wrong.err;
  EXPECT_NE(wrong.err.find("d_model 16"), std::string::npos) << wrong.err;
  EXPECT_NE(wrong.err.find("d_model 64"), std::string::npos) << wrong.err;
  // A file of another kind (not an encoder at all).
  write_safetensors(dir.file("other.safetensors"), {{"decoder.weight", torch::zeros({2, 2})}});
  const CliResult other =
      run_cli({"model", "summary", "--config", experiments("scales/tiny.yaml"), "--vertices", "8", "--set",
               "model.text_encoder.weights=" + dir.file("other.safetensors")});
  EXPECT_EQ(other.code, 1);
  EXPECT_NE(other.err.find("unexpected"), std::string::npos) << other.err;
  EXPECT_NE(other.err.find("missing"), std::string::npos) << other.err;
}

}  // namespace
}  // namespace phonemenet
