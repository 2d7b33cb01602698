#include "phonemenet/cli/cli.h"

int main(int argc, char** argv) {
  return phonemenet::cli::run_cli(argc, argv);
}
