// Errors, runtime (threads, seeds, BLAS detection), progress bar, and the CLI skeleton.
#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <torch/cuda.h>
#include <torch/types.h>

#include <algorithm>
#include <cstdlib>
#include <thread>

#include "phonemenet/cli/cli.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/core/runtime.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

TEST(Errors, FormatErrorCarriesLocation) {
  FormatError e("take.csv", 3, "column 'JawOpen': expected a number, got 'abc'");
  EXPECT_STREQ(e.what(), "take.csv:3: column 'JawOpen': expected a number, got 'abc'");
  EXPECT_EQ(e.line(), 3);
  FormatError o = FormatError::at_offset("w.npy", 10, "bad magic");
  EXPECT_STREQ(o.what(), "w.npy@10: bad magic");
  EXPECT_EQ(o.offset(), 10);
  EXPECT_EQ(quote("a\nb"), "'a\\nb'");
  EXPECT_EQ(quote(std::string(100, 'x'), 5), "'xxxxx...'");
}

TEST(Runtime, ThreadsAndSeeds) {
  RunConfig run;
  run.threads = 2;
  run.seed = 42;
  RuntimeInfo info = setup_runtime(run);
  EXPECT_EQ(info.threads, 2);
  EXPECT_EQ(at::get_num_threads(), 2);
  torch::Tensor a = torch::rand({4});
  setup_runtime(run);
  torch::Tensor b = torch::rand({4});
  EXPECT_TRUE(torch::equal(a, b));
  set_threads(1);
  run.device = "cuda:0";
  if (!torch::cuda::is_available()) {
    PN_EXPECT_THROW_WITH(setup_runtime(run), DataError, "no usable CUDA device");
  }
}

TEST(Runtime, DetectsLoadedBlas) {
  BlasInfo info = detect_blas(true);
  EXPECT_FALSE(info.library.empty());
  EXPECT_GT(info.gflops, 0.0);
  EXPECT_NE(info.str().find(info.name), std::string::npos);
}

TEST(Resources, EmbeddedFilesAreReadable) {
  std::string_view self = resource("phonemenet/core/resources.h");
  EXPECT_NE(self.find("compiled into the library"), std::string_view::npos);
  EXPECT_TRUE(has_resource("phonemenet/core/resources.h"));
  PN_EXPECT_THROW_WITH(resource("nope.txt"), DataError, "'nope.txt' does not exist");
}

TEST(Progress, RendersCountRateAndEta) {
  Progress p("synth", 10);
  p.set_tty(false);
  p.advance(4);
  std::string line = p.render(10);
  EXPECT_NE(line.find("synth [====>     ] 4/10"), std::string::npos) << line;
  EXPECT_NE(line.find("ETA"), std::string::npos) << line;
  p.finish();
  EXPECT_EQ(format_duration(65), "1:05");
  EXPECT_EQ(format_duration(3723), "1:02:03");
}

TEST(Progress, ResumedCountAndNote) {
  // A resumed epoch: 6 of 10 batches were done before; the note (the trainer's running loss) follows
  // the count; close() logs nothing more off a TTY.
  Progress p("stage epoch 2/4", 10);
  p.set_tty(false);
  p.start_at(6);
  p.set_note("loss 0.125");
  p.update(7);
  const std::string line = p.render(10);
  EXPECT_NE(line.find("stage epoch 2/4 [=======>  ] 7/10 loss 0.125 "), std::string::npos) << line;
  p.close();
  p.close();  // idempotent
}

TEST(Cli, HelpVersionAndUsageErrors) {
  auto help = test::run_cli({"--help"});
  EXPECT_EQ(help.code, 0);
  for (const char* cmd : {"data", "g2p", "train", "evaluate", "synthesize", "render"}) {
    EXPECT_NE(help.out.find(cmd), std::string::npos) << cmd;
  }
  auto version = test::run_cli({"--version"});
  EXPECT_EQ(version.code, 0);
  EXPECT_NE(version.out.find("libtorch "), std::string::npos) << version.out;
  EXPECT_NE(version.out.find("BLAS "), std::string::npos) << version.out;

  auto none = test::run_cli({});
  EXPECT_EQ(none.code, 2);
  auto bad = test::run_cli({"train", "--stage", "everything", "--config", "x.yaml"});
  EXPECT_EQ(bad.code, 2);
  EXPECT_NE(bad.err.find("error: "), std::string::npos);
  auto unknown = test::run_cli({"frobnicate"});
  EXPECT_EQ(unknown.code, 2);
}

// The computing commands run with libgomp's short spin (main.cpp re-executes them with
// GOMP_SPINCOUNT=1000); light ones, and a policy the user set, are left alone.
TEST(Cli, ComputingCommandsRunWithAShortOpenMPSpin) {
  const std::string bin = test::phonemenet_bin();
  ASSERT_FALSE(bin.empty());
  test::TempDir dir("spin");
  auto run = [&](const std::string& env, const std::string& args) {
    const std::string out = dir.file("out.txt");
    const int rc = std::system(
        ("env -u GOMP_SPINCOUNT -u OMP_WAIT_POLICY " + env + " " + bin + " " + args + " > " + out + " 2>&1")
            .c_str());
    EXPECT_EQ(rc, 0) << args;
    return test::read_file(out);
  };
  EXPECT_NE(run("", "train --version").find("OpenMP wait: GOMP_SPINCOUNT=1000"), std::string::npos);
  EXPECT_NE(run("", "--version").find("OpenMP wait: libgomp default"), std::string::npos);
  EXPECT_NE(run("OMP_WAIT_POLICY=passive", "train --version").find("OMP_WAIT_POLICY=passive"),
            std::string::npos);
  EXPECT_EQ(run("OMP_WAIT_POLICY=passive", "train --version").find("GOMP_SPINCOUNT"), std::string::npos);
}

TEST(Runtime, AutoThreadsTakeOmpNumThreadsOrTheFreeCores) {
  const char* old = std::getenv("OMP_NUM_THREADS");
  const std::string saved = old ? old : "";
  ::setenv("OMP_NUM_THREADS", "3", 1);
  std::string why;
  EXPECT_EQ(auto_threads(&why), 3);
  EXPECT_EQ(why, "OMP_NUM_THREADS=3");
  ::unsetenv("OMP_NUM_THREADS");
  const int n = auto_threads(&why);
  EXPECT_GE(n, 1);
  EXPECT_LE(n, static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
  EXPECT_NE(why.find("other runnable task"), std::string::npos) << why;
  if (!saved.empty()) ::setenv("OMP_NUM_THREADS", saved.c_str(), 1);
}

TEST(Cli, VersionWarnsOnReferenceBlas) {
  // A real process with the reference BLAS forced in front of the selected one.
  const std::string ref = "/usr/lib/x86_64-linux-gnu/blas";
  if (!std::filesystem::exists(ref + "/libblas.so.3"))
    PN_SKIP_MISSING_DEPENDENCY("reference BLAS (libblas3) not installed");
  const std::string bin = test::phonemenet_bin();
  ASSERT_FALSE(bin.empty());
  test::TempDir dir("blas");
  const std::string out = dir.file("out.txt");
  int rc = std::system(("LD_LIBRARY_PATH=" + ref + " " + bin + " --version > " + out + " 2>&1").c_str());
  ASSERT_EQ(rc, 0);
  std::string text = test::read_file(out);
  EXPECT_NE(text.find("reference BLAS"), std::string::npos) << text;
  EXPECT_NE(text.find("warning"), std::string::npos) << text;
}

}  // namespace
}  // namespace phonemenet
