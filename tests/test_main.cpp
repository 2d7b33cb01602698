#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <torch/utils.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <random>
#include <sstream>
#include <stdexcept>

#include "phonemenet/cli/cli.h"
#include "phonemenet/core/log.h"
#include "tests/support.h"

namespace phonemenet::test {

TempDir::TempDir(const std::string& name) {
  static int counter = 0;
  std::filesystem::path base(::testing::TempDir());
  path_ = base / ("phonemenet_" + name + "_" + std::to_string(getpid()) + "_" + std::to_string(counter++));
  std::filesystem::remove_all(path_);
  std::filesystem::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  if (!std::getenv("PHONEMENET_KEEP_TEMP")) std::filesystem::remove_all(path_, ec);
}

std::string env_or(const char* name, const std::string& fallback) {
  const char* v = std::getenv(name);
  return v && *v ? std::string(v) : fallback;
}

bool dependencies_required() {
  const char* v = std::getenv("PHONEMENET_REQUIRE_DEPENDENCIES");
  if (v == nullptr || *v == 0 || std::string(v) == "0") return false;
  if (std::string(v) == "1") return true;
  throw std::invalid_argument(std::string("PHONEMENET_REQUIRE_DEPENDENCIES: expected 0 or 1, got '") + v +
                              "'");
}

std::string phonemenet_bin() {
  return env_or("PHONEMENET_BIN", PHONEMENET_TEST_BIN);
}

std::string test_data(const std::string& relative) {
  std::string root = env_or("PHONEMENET_TEST_DATA", std::string(PHONEMENET_TEST_SOURCE_DIR) + "/data");
  return relative.empty() ? root : root + "/" + relative;
}

std::string ict_facekit_dir() {
  std::string dir =
      env_or("PHONEMENET_SHARED_DIR", std::string(PHONEMENET_TEST_SOURCE_DIR) + "/../../shared") +
      "/ict-facekit";
  return std::filesystem::exists(dir + "/generic_neutral_mesh.obj") ? dir : "";
}

void write_file(const std::string& path, const std::string& content) {
  std::ofstream out(path, std::ios::binary);
  out << content;
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

CliResult run_cli(const std::vector<std::string>& args) {
  CliResult r;
  fflush(stdout);
  fflush(stderr);
  testing::internal::CaptureStdout();
  testing::internal::CaptureStderr();
  r.code = phonemenet::cli::run_cli(args);
  fflush(stdout);
  fflush(stderr);
  r.out = testing::internal::GetCapturedStdout();
  r.err = testing::internal::GetCapturedStderr();
  return r;
}

}  // namespace phonemenet::test

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  at::set_num_threads(1);
  torch::manual_seed(0);
  phonemenet::init_logging(-1);
  return RUN_ALL_TESTS();
}
