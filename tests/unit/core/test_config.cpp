// Config system: strict keys with suggestions, missing keys, wrong types with lines,
// overrides, includes, and the resolved config round trip.
#include <gtest/gtest.h>

#include "phonemenet/config/experiment.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

using test::TempDir;
using test::write_file;

ExperimentConfig from_text(const std::string& text, const std::vector<std::string>& overrides = {}) {
  ConfigSource src = load_config_string(text, "exp.yaml");
  for (const auto& o : overrides) apply_override(src, o);
  return experiment_from_source(src);
}

TEST(Config, ParsesAndFillsDefaults) {
  ExperimentConfig c = from_text("data:\n  root: corpus\nrun:\n  seed: 7\n");
  EXPECT_EQ(c.data.root, "corpus");
  EXPECT_EQ(c.data.format, "arkit");
  EXPECT_EQ(c.data.fps, 30);
  EXPECT_EQ(c.data.max_frames, 150);
  EXPECT_EQ(c.run.seed, 7);
  EXPECT_EQ(c.run.device, "cpu");
  EXPECT_NE(c.resolved_yaml.find("max_frames: 150"), std::string::npos) << c.resolved_yaml;
}

TEST(Config, UnknownKeyNamesPathLineAndSuggestion) {
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  max_frams: 10\n"), ConfigError,
                       "exp.yaml:3: data.max_frams: unknown key; did you mean 'max_frames'?");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\nrnu:\n  seed: 1\n"), ConfigError,
                       "exp.yaml:3: rnu: unknown key; did you mean 'run'?");
  // Far from everything: no suggestion, but the known keys are listed.
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  zzzzzz: 1\n"), ConfigError, "(known: ");
  // Sections without keys yet reject everything.
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\ntrain:\n  epochs: 3\n"), ConfigError,
                       "exp.yaml:4: train.epochs: unknown key");
}

TEST(Config, MissingRequiredKey) {
  PN_EXPECT_THROW_WITH(from_text("data:\n  fps: 30\n"), ConfigError,
                       "exp.yaml:1: data.root: required key is missing");
  PN_EXPECT_THROW_WITH(from_text("run:\n  seed: 1\n"), ConfigError, "data.root: required key is missing");
}

TEST(Config, WrongTypeNamesLineAndValue) {
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\nrun:\n  threads: two\n"), ConfigError,
                       "exp.yaml:4: run.threads: expected an integer, got 'two'");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  fps: 29.97\n"), ConfigError,
                       "exp.yaml:3: data.fps: expected an integer, got '29.97'");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: [a, b]\n"), ConfigError,
                       "exp.yaml:2: data.root: expected a string, got a list");
  PN_EXPECT_THROW_WITH(from_text("data: 5\n"), ConfigError, "data: expected a section");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  format: npy\n"), ConfigError,
                       "data.format: expected one of arkit|beat|meshes|vocaset, got 'npy'");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  fps:\n"), ConfigError, "data.fps: has no value");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\nrun:\n  device: gpu\n"), ConfigError,
                       "run.device: expected cpu, cuda or cuda:N, got 'gpu'");
}

TEST(Config, InvalidYamlAndDuplicateKeys) {
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: [x\n"), ConfigError, "exp.yaml:");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n  root: y\n"), ConfigError,
                       "exp.yaml:3: data.root: duplicate key");
}

TEST(Config, OverridesApplyBeforeConversion) {
  ExperimentConfig c = from_text("data:\n  root: x\nrun:\n  threads: 1\n",
                                 {"run.threads=4", "data.root=/some/corpus", "run.dir=runs/try1"});
  EXPECT_EQ(c.run.threads, 4);
  EXPECT_EQ(c.data.root, "/some/corpus");
  EXPECT_EQ(c.run.dir, "runs/try1");
  // Overrides are checked as strictly as files, and say where they came from.
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n", {"run.thread=4"}), ConfigError,
                       "--set run.thread=4: run.thread: unknown key; did you mean 'threads'?");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n", {"run.threads=many"}), ConfigError,
                       "--set run.threads=many: run.threads: expected an integer, got 'many'");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n", {"run.threads"}), ConfigError,
                       "expected key.path=value");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n", {"data.root.sub=1"}), ConfigError,
                       "data.root is a value, not a section");
  PN_EXPECT_THROW_WITH(from_text("data:\n  root: x\n", {"data..fps=1"}), ConfigError, "empty component");
}

TEST(Config, IncludesMergeDeeplyAndReportTheRightFile) {
  TempDir dir("config");
  write_file(dir.file("family.yaml"), "data:\n  root: shared_corpus\n  max_frames: 90\nrun:\n  seed: 3\n");
  write_file(dir.file("exp.yaml"), "base: family.yaml\ndata:\n  fps: 25\nrun:\n  threads: 1\n");
  ExperimentConfig c = load_experiment(dir.file("exp.yaml"), {});
  EXPECT_EQ(c.data.root, "shared_corpus");
  EXPECT_EQ(c.data.max_frames, 90);
  EXPECT_EQ(c.data.fps, 25);
  EXPECT_EQ(c.run.seed, 3);
  EXPECT_EQ(c.run.threads, 1);

  // An error in the base file names the base file and its line.
  write_file(dir.file("bad_base.yaml"), "data:\n  root: x\n  rigg: procedural\n");
  write_file(dir.file("child.yaml"), "base: bad_base.yaml\nrun:\n  seed: 1\n");
  PN_EXPECT_THROW_WITH(load_experiment(dir.file("child.yaml"), {}), ConfigError,
                       "bad_base.yaml:3: data.rigg: unknown key; did you mean 'rig'?");

  // Cycles and missing includes are errors.
  write_file(dir.file("a.yaml"), "base: b.yaml\n");
  write_file(dir.file("b.yaml"), "base: a.yaml\n");
  PN_EXPECT_THROW_WITH(load_experiment(dir.file("a.yaml"), {}), ConfigError, "include cycle");
  write_file(dir.file("c.yaml"), "base: nowhere.yaml\n");
  PN_EXPECT_THROW_WITH(load_experiment(dir.file("c.yaml"), {}), ConfigError, "cannot read included file");
}

TEST(Config, ResolvedConfigRoundTrips) {
  ExperimentConfig a =
      from_text("data:\n  root: corpus\n  rig: ict\nrun:\n  seed: 11\n  device: cuda:1\n", {"run.threads=3"});
  ExperimentConfig b = from_text(a.resolved_yaml);
  EXPECT_EQ(a.resolved_yaml, b.resolved_yaml);
  EXPECT_EQ(b.data.rig, "ict");
  EXPECT_EQ(b.run.seed, 11);
  EXPECT_EQ(b.run.threads, 3);
  EXPECT_EQ(b.run.device, "cuda:1");
  // Every default is written out.
  for (const char* key :
       {"root:", "format:", "rig:", "fps:", "max_frames:", "dir:", "seed:", "threads:", "device:"}) {
    EXPECT_NE(a.resolved_yaml.find(key), std::string::npos) << key << "\n" << a.resolved_yaml;
  }
}

TEST(Config, ReaderTypesAndSuggestions) {
  ConfigSource src = load_config_string("a: true\nb: [1, 2]\nc: [x, y]\nd: 0.25\ne: 9000000000\n", "t.yaml");
  ConfigReader r(src);
  EXPECT_TRUE(r.required<bool>("a"));
  EXPECT_EQ(r.required<std::vector<int>>("b"), (std::vector<int>{1, 2}));
  EXPECT_EQ(r.required<std::vector<std::string>>("c"), (std::vector<std::string>{"x", "y"}));
  EXPECT_DOUBLE_EQ(r.required<double>("d"), 0.25);
  EXPECT_EQ(r.required<int64_t>("e"), 9000000000LL);
  EXPECT_FALSE(r.optional<int>("missing").has_value());
  r.finish();
  ConfigSource src2 = load_config_string("e: 9000000000\nf: yes\n", "t.yaml");
  ConfigReader r2(src2);
  PN_EXPECT_THROW_WITH(r2.required<int>("e"), ConfigError, "expected an integer");
  PN_EXPECT_THROW_WITH(r2.required<bool>("f"), ConfigError, "t.yaml:2: f: expected true or false, got 'yes'");
  EXPECT_EQ(closest_match("hiden", {"hidden", "heads"}), "hidden");
  EXPECT_EQ(closest_match("qqq", {"hidden", "heads"}), "");
  EXPECT_EQ(edit_distance("kitten", "sitting"), 3u);
}

}  // namespace
}  // namespace phonemenet
