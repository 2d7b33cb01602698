#include <stdlib.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>

#include "phonemenet/cli/cli.h"

int main(int argc, char** argv) {
  // OpenMP (libgomp, loaded with libtorch and OpenBLAS) reads its wait policy while it loads, before
  // main. Its default spins a worker ~300k times after every parallel region, which starves any other
  // process on the cores (a training step 22-35x, synthesize 35-215x slower beside one training run).
  // Started without a policy of the user's, the program runs itself again with GOMP_SPINCOUNT=1000:
  // the same speed alone, about 2x (the fair share) beside another run. docs/performance.md.
  // Only the commands that compute for a while pay for the second start (about 0.3 s).
  bool heavy = false;
  for (int i = 1; i < argc && !heavy; ++i)
    for (const char* c :
         {"train", "pretrain", "synthesize", "stream", "evaluate", "experiment", "bench", "render"})
      heavy = heavy || std::strcmp(argv[i], c) == 0;
  if (heavy && std::getenv("OMP_WAIT_POLICY") == nullptr && std::getenv("GOMP_SPINCOUNT") == nullptr) {
    ::setenv("GOMP_SPINCOUNT", "1000", 1);
    ::execv("/proc/self/exe", argv);  // returns only when it fails: go on with the default policy
  }
  return phonemenet::cli::run_cli(argc, argv);
}
