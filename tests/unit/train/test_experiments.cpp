// Every experiment config in experiments/ loads strictly and builds its models; Table 1's values.
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <yaml-cpp/yaml.h>

#include <filesystem>

#include "phonemenet/config/experiment.h"
#include "phonemenet/config/model_config.h"
#include "phonemenet/core/errors.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

namespace fs = std::filesystem;

std::string experiments_dir() {
  return test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/experiments";
}

std::vector<std::string> yaml_files(const std::string& sub) {
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(experiments_dir() + sub))
    if (e.path().extension() == ".yaml") out.push_back(fs::absolute(e.path()).string());
  std::sort(out.begin(), out.end());
  return out;
}

/// The whole configs (experiments/ and experiments/scales/; table2.yaml is a spec, not a config),
/// and each ablation overlay layered on each scale, as `experiment run` layers them.
std::vector<ExperimentConfig> all_configs() {
  std::vector<ExperimentConfig> out;
  std::vector<std::string> scales = yaml_files("/scales");
  for (const auto& sub : {std::string(), std::string("/scales")})
    for (const auto& path : yaml_files(sub)) {
      // Experiment specs (table2.yaml, encoder.yaml: `methods:`) and the pretraining config are not configs.
      const YAML::Node top = YAML::LoadFile(path);
      if (top["methods"] || top["pretrain"]) continue;
      SCOPED_TRACE(path);
      out.push_back(load_experiment(path, {}));
    }
  std::vector<std::string> overlays = yaml_files("/ablations");
  for (const auto& o : yaml_files("/encoder")) overlays.push_back(o);
  for (const auto& o : yaml_files("/causal")) overlays.push_back(o);
  for (const auto& overlay : overlays)
    for (const auto& scale : scales) {
      SCOPED_TRACE(overlay + " on " + scale);
      const std::string text = "base: [\"" + scale + "\", \"" + overlay + "\"]\n";
      out.push_back(experiment_from_source(load_config_string(text, "layered", experiments_dir())));
    }
  return out;
}

TEST(Experiments, EveryConfigLoadsAndBuildsItsModels) {
  const auto configs = all_configs();
  ASSERT_GE(configs.size(),
            3u + 3u + 8u * 3u);  // configs, scales, 5 ablation + 3 encoder + 1 causal overlays x 3 scales
  for (const auto& cfg : configs) {
    SCOPED_TRACE(cfg.source_file + " " + cfg.run.dir);
    EXPECT_FALSE(cfg.resolved_yaml.empty());
    // A few vertices keep the build cheap; every other size is the config's.
    const int64_t vertices = 8;
    VqVae vq(vqvae_options(cfg.model, vertices));
    EXPECT_GT(vq->parameters().size(), 0u);
    PhonemeNet net(phonemenet_options(cfg.model, vertices, 4));
    EXPECT_GT(net->parameters().size(), 0u);
  }
}

TEST(Experiments, Table1Values) {
  const ExperimentConfig single = load_experiment(experiments_dir() + "/single_subject.yaml", {});
  const ExperimentConfig multi = load_experiment(experiments_dir() + "/multi_subject.yaml", {});
  EXPECT_EQ(vqvae_options(single.model, 8).n_embed(), 128);
  EXPECT_EQ(vqvae_options(multi.model, 8).n_embed(), 256);
  EXPECT_EQ(phonemenet_options(multi.model, 8, 4).modulation.chunk(), 10);
  EXPECT_EQ(phonemenet_options(multi.model, 8, 4).mode(), SubjectMode::kMulti);
  EXPECT_EQ(phonemenet_options(single.model, 8, 1).mode(), SubjectMode::kSingle);
  EXPECT_EQ(single.train.stage("vqvae").epochs, 1000);
  EXPECT_EQ(single.train.stage("phonemenet").epochs, 4000);
  EXPECT_EQ(multi.train.stage("vqvae").epochs, 100);
  EXPECT_EQ(multi.train.stage("phonemenet").epochs, 200);
  EXPECT_DOUBLE_EQ(single.train.stage("phonemenet").lr, 1e-5);
  EXPECT_DOUBLE_EQ(multi.train.stage("phonemenet").lr, 1e-6);
  for (const auto* c : {&single, &multi}) {
    EXPECT_EQ(c->train.stage("phonemenet").optimizer, "adam");
    EXPECT_EQ(c->train.stage("phonemenet").schedule, "cosine");
    EXPECT_DOUBLE_EQ(c->train.stage("phonemenet").weight_decay, 0.0);
    EXPECT_DOUBLE_EQ(c->train.stage("phonemenet").eps, 1e-8);
    EXPECT_DOUBLE_EQ(c->model.kl_weight, 0.001);
    EXPECT_GT(c->train.stage("phonemenet").clip, 0.0);
    EXPECT_EQ(c->train.stage("phonemenet").batch_size, 1);
  }
}

TEST(Experiments, TrainSectionIsStrict) {
  const std::string base = experiments_dir() + "/quickstart.yaml";
  try {
    load_experiment(base, {"train.vqvae.lrr=0.1"});
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("did you mean 'lr'"), std::string::npos) << e.what();
  }
  EXPECT_THROW(load_experiment(base, {"train.phonemenet.schedule=linear"}), ConfigError);
  EXPECT_THROW(load_experiment(base, {"train.vqvae.epochs=0"}), ConfigError);
  EXPECT_THROW(load_experiment(base, {"train.phonemenet.betas=[0.9]"}), ConfigError);
  PN_EXPECT_THROW_WITH(load_experiment(base, {"train.phonemenet.scheduled_sampling=1.5"}), ConfigError,
                       "scheduled_sampling");
  EXPECT_THROW(load_experiment(base, {"train.vqvae.scheduled_sampling=0.5"}), ConfigError);  // stage 2 only
  EXPECT_DOUBLE_EQ(load_experiment(base, {"train.phonemenet.scheduled_sampling=0.25"})
                       .train.stage("phonemenet")
                       .scheduled_sampling,
                   0.25);
  const ExperimentConfig c = load_experiment(base, {"model.vqvae_run=/some/run"});
  EXPECT_EQ(c.train.vqvae_run, "/some/run");
  EXPECT_NE(c.resolved_yaml.find("vqvae_run: /some/run"), std::string::npos);
}

}  // namespace
}  // namespace phonemenet
