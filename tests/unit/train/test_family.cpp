// Families own their stages (train/family.h, config/train_config.h): a toy family with a stage of
// its own is one family entry and one stage section; the config reader, TrainConfig::stage, the
// resume-safe keys, --stage and the error messages all take it from there.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "phonemenet/config/experiment.h"
#include "phonemenet/config/train_config.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/train_run.h"
#include "phonemenet/train/trainer.h"

namespace phonemenet {
namespace test_family_detail {

/// What the toy family's train function saw (the stage and its epochs).
std::string trained_stage;
int trained_epochs = 0;

TrainResult toy_train(const ExperimentConfig& cfg, const TrainRunOptions& o, bool) {
  trained_stage = o.stage;
  trained_epochs = cfg.train.stage(o.stage).epochs;
  TrainResult r;
  r.epochs = trained_epochs;
  return r;
}

/// The toy section and family for one test, taken out again whatever the test does.
class ToyFamily {
 public:
  ToyFamily() {
    StageSection s;
    s.name = "toy";
    s.what = "a toy family's only stage";
    s.defaults.epochs = 7;
    s.defaults.lr = 3e-4;
    s.keys = kStageLipWeight;
    add_stage_section(s);
    ModelFamily f;
    f.name = "toy";
    f.stages = {"toy"};
    f.train = &toy_train;
    add_model_family(f);
  }
  ~ToyFamily() {
    remove_model_family("toy");
    remove_stage_section("toy");
  }
};

ExperimentConfig config_of(const std::string& yaml) {
  return experiment_from_source(load_config_string("data:\n  root: corpus\n" + yaml, "toy.yaml"));
}

TEST(Family, AToyFamilyIsItsEntryAndItsStageSection) {
  {
    const ToyFamily toy;
    // Its section: defaults, read strictly with the keys it declares.
    EXPECT_EQ(TrainConfig().stage("toy").epochs, 7);
    const ExperimentConfig cfg = config_of("train:\n  toy:\n    epochs: 3\n    lip_weight: 2\n");
    EXPECT_EQ(cfg.train.stage("toy").epochs, 3);
    EXPECT_DOUBLE_EQ(cfg.train.stage("toy").lr, 3e-4);
    EXPECT_DOUBLE_EQ(cfg.train.stage("toy").lip_weight, 2.0);
    EXPECT_EQ(cfg.train.stage("vqvae").epochs, TrainConfig().stage("vqvae").epochs);  // the others untouched
    try {
      config_of("train:\n  toy:\n    feedback: prefix\n");  // stage 2's key, not the toy's
      ADD_FAILURE() << "feedback accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("feedback"), std::string::npos) << e.what();
    }
    try {
      config_of("train:\n  toy:\n    select: generated_lve\n");
      ADD_FAILURE() << "generated_lve accepted";
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("(phonemenet)"), std::string::npos) << e.what();
    }
    // --stage, the messages and the resume keys know it.
    EXPECT_EQ(&family_of_stage("toy"), &model_families().back());
    const std::vector<std::string> stages = training_stages();
    EXPECT_EQ(stages.back(), "toy");
    try {
      family_of_stage("toys");
      ADD_FAILURE();
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("codetalker, toy"), std::string::npos) << e.what();
    }
    try {
      (void)cfg.train.stage("toys");
      ADD_FAILURE();
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find("codetalker, toy)"), std::string::npos) << e.what();
    }
    const std::vector<std::string> safe = safe_resume_keys();
    EXPECT_NE(std::find(safe.begin(), safe.end(), "train.toy.epochs"), safe.end());
    EXPECT_EQ(std::find(safe.begin(), safe.end(), "train.toy.lr"), safe.end());
    // `train --stage toy` runs its train function with its section.
    TrainRunOptions o;
    o.stage = "toy";
    EXPECT_EQ(train_experiment(cfg, o, false).epochs, 3);
    EXPECT_EQ(trained_stage, "toy");
    // A second family cannot take its stage; a family's stage needs a section.
    ModelFamily thief;
    thief.name = "toy";
    thief.stages = {"toy"};
    EXPECT_THROW(add_model_family(thief), ConfigError);
    ModelFamily homeless;
    homeless.name = "nowhere";
    homeless.stages = {"nowhere"};
    EXPECT_THROW(add_model_family(homeless), ConfigError);
  }
  // Gone again: the config refuses the section, --stage the stage.
  EXPECT_THROW(config_of("train:\n  toy:\n    epochs: 3\n"), ConfigError);
  EXPECT_THROW(family_of_stage("toy"), ConfigError);
  EXPECT_THROW(remove_model_family("phonemenet"), ConfigError);
  EXPECT_THROW(remove_stage_section("vqvae"), ConfigError);
}

// Every built-in family's stage has its section, and every section of an experiment's train: has
// a family that trains it.
TEST(Family, EveryStageHasOneSectionAndEverySectionAFamily) {
  for (const ModelFamily& f : model_families())
    for (const std::string& s : f.stages) EXPECT_NE(find_stage_section(s), nullptr) << f.name << " " << s;
  for (const StageSection& s : stage_sections()) {
    if (!s.in_train) continue;
    EXPECT_NO_THROW(family_of_stage(s.name)) << s.name;
  }
  EXPECT_EQ(safe_resume_keys().front(), "train.vqvae.epochs");
}

}  // namespace test_family_detail
}  // namespace phonemenet
