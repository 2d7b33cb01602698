#pragma once
// Shared test helpers: temp dirs, paths to test data and the shared rig.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

namespace phonemenet::test {

/// A fresh empty directory under the gtest temp dir, removed at destruction.
class TempDir {
 public:
  explicit TempDir(const std::string& name = "pn");
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

/// Environment variable or a fallback.
std::string env_or(const char* name, const std::string& fallback);

/// Path of the built `phonemenet` executable.
std::string phonemenet_bin();

/// tests/data (checked-in tiny files).
std::string test_data(const std::string& relative = "");

/// ../shared/ict-facekit when present, else "" (tests that need it GTEST_SKIP()).
std::string ict_facekit_dir();

/// Writes text to a file (binary mode).
void write_file(const std::string& path, const std::string& content);
std::string read_file(const std::string& path);

/// True when PHONEMENET_REQUIRE_DEPENDENCIES is "1" (.ci/run sets it): a test that would skip for a
/// missing dependency scripts/setup.sh installs (python3 with torch and numpy, OSMesa, ffmpeg, ALSA,
/// the reference BLAS) fails instead. Any other value is refused, naming it.
bool dependencies_required();

/// Runs the CLI in-process, capturing stdout and stderr.
struct CliResult {
  int code = 0;
  std::string out, err;
};
CliResult run_cli(const std::vector<std::string>& args);

}  // namespace phonemenet::test

/// EXPECT that `stmt` throws `type` whose what() contains `substr`.
#define PN_EXPECT_THROW_WITH(stmt, type, substr)                                 \
  do {                                                                           \
    try {                                                                        \
      stmt;                                                                      \
      ADD_FAILURE() << "expected " #type " containing \"" << (substr) << "\"";   \
    } catch (const type& e__) {                                                  \
      EXPECT_NE(std::string(e__.what()).find(substr), std::string::npos)         \
          << "message: " << e__.what() << "\nexpected to contain: " << (substr); \
    }                                                                            \
  } while (0)

/// Skips the test for a missing dependency that scripts/setup.sh installs (`message` is streamed as
/// GTEST_SKIP's: `PN_SKIP_MISSING_DEPENDENCY(python() << " has no numpy")`), or fails it when
/// dependencies_required(). Skips for what setup.sh does not install (the ICT-FaceKit rig, opt-in
/// environment variables) stay GTEST_SKIP.
#define PN_SKIP_MISSING_DEPENDENCY(message)                                                  \
  do {                                                                                       \
    if (::phonemenet::test::dependencies_required()) {                                       \
      GTEST_FAIL() << "PHONEMENET_REQUIRE_DEPENDENCIES=1 and a dependency scripts/setup.sh " \
                      "installs is missing: "                                                \
                   << message;                                                               \
    }                                                                                        \
    GTEST_SKIP() << message;                                                                 \
  } while (0)
