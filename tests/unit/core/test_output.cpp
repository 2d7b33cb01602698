// core/output.h: the one output helper. A regular file is replaced complete or not at all; a FIFO or a
// device node is written into and never replaced by a regular file (as root, a rename over /dev/null
// would replace the system's node); a folder is refused; a link the user named is followed, a link
// inside an output folder is replaced as a name.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <thread>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "tests/support.h"

namespace phonemenet {
namespace output_test {

namespace fs = std::filesystem;

mode_t mode_of(const std::string& p) {
  struct stat st {};
  return ::lstat(p.c_str(), &st) == 0 ? st.st_mode : 0;
}

size_t entries(const fs::path& dir) {
  size_t n = 0;
  for (const auto& e : fs::directory_iterator(dir)) (void)e, ++n;
  return n;
}

TEST(Output, RegularFilesAreReplacedWholeAndNothingIsLeftBeside) {
  test::TempDir dir("out_reg");
  write_output(dir.file("sub/a.txt"), "one");  // the parent is made
  EXPECT_EQ(read_file_bytes(dir.file("sub/a.txt")), "one");
  write_output(dir.file("sub/a.txt"), "two");
  EXPECT_EQ(read_file_bytes(dir.file("sub/a.txt")), "two");
  write_output_with(dir.file("sub/b.wav"), [](const std::string& tmp) {
    EXPECT_EQ(fs::path(tmp).extension(), ".wav");  // writers that choose a format by name see it
    write_file_bytes(tmp, "RIFF");
  });
  EXPECT_EQ(read_file_bytes(dir.file("sub/b.wav")), "RIFF");
  // A writer that fails leaves the old file and no temporary.
  EXPECT_THROW(write_output_with(dir.file("sub/a.txt"),
                                 [](const std::string& tmp) {
                                   write_file_bytes(tmp, "half");
                                   throw DataError("writer failed");
                                 }),
               DataError);
  EXPECT_EQ(read_file_bytes(dir.file("sub/a.txt")), "two");
  EXPECT_EQ(entries(dir.path() / "sub"), 2u);
}

TEST(Output, FifosAndDeviceNodesAreWrittenIntoNeverReplaced) {
  test::TempDir dir("out_dev");
  const std::string fifo = dir.file("pipe");
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  for (int k = 0; k < 2; ++k) {
    std::string got;
    std::thread reader([&] {
      const int fd = ::open(fifo.c_str(), O_RDONLY);
      char buf[64];
      ssize_t n;
      while ((n = ::read(fd, buf, sizeof buf)) > 0) got.append(buf, static_cast<size_t>(n));
      ::close(fd);
    });
    if (k == 0)
      write_output(fifo, "through the pipe");
    else
      write_output_with(fifo, [](const std::string& tmp) { write_file_bytes(tmp, "through the pipe"); });
    reader.join();
    EXPECT_EQ(got, "through the pipe");
    EXPECT_TRUE(S_ISFIFO(mode_of(fifo)));
  }
  EXPECT_EQ(check_output_path(fifo), OutputKind::kStream);
  EXPECT_EQ(check_output_path("/dev/null"), OutputKind::kStream);
  write_output("/dev/null", "gone");
  write_file_atomic("/dev/null", "gone");  // the primitive under checkpoints and caches too
  write_output_with("/dev/null", [](const std::string& tmp) { write_file_bytes(tmp, "gone"); });
  EXPECT_TRUE(S_ISCHR(mode_of("/dev/null")));
  if (fs::exists("/dev/full")) {
    PN_EXPECT_THROW_WITH(write_output("/dev/full", "x"), DataError, "/dev/full: write failed");
    EXPECT_TRUE(S_ISCHR(mode_of("/dev/full")));
  }
  PN_EXPECT_THROW_WITH(check_output_path(dir.path().string(), "--wav"), DataError, "is a folder");
  PN_EXPECT_THROW_WITH(write_output(dir.path().string(), "x"), DataError, "is a folder");
}

TEST(Output, ALinkTheUserNamedIsFollowedALinkInsideAnOutputIsReplaced) {
  test::TempDir dir("out_link");
  test::write_file(dir.file("target.txt"), "old");
  fs::create_symlink("target.txt", dir.file("named.txt"));
  write_output(dir.file("named.txt"), "new");  // --out named.txt: the file it points to is written
  EXPECT_TRUE(S_ISLNK(mode_of(dir.file("named.txt"))));
  EXPECT_EQ(read_file_bytes(dir.file("target.txt")), "new");
  fs::create_symlink(dir.file("target.txt"), dir.file("inside.txt"));
  write_output(dir.file("inside.txt"), "mine", OutputLink::kReplace);  // a name in our folder
  EXPECT_TRUE(S_ISREG(mode_of(dir.file("inside.txt"))));
  EXPECT_EQ(read_file_bytes(dir.file("inside.txt")), "mine");
  EXPECT_EQ(read_file_bytes(dir.file("target.txt")), "new");  // what it pointed to is untouched
  fs::create_symlink("/dev/null", dir.file("to_null"));
  write_output(dir.file("to_null"), "x");
  EXPECT_TRUE(S_ISLNK(mode_of(dir.file("to_null"))));
  EXPECT_TRUE(S_ISCHR(mode_of("/dev/null")));
  fs::create_symlink(dir.file("nowhere/x.txt"), dir.file("dangling"));  // no folders made for a link
  PN_EXPECT_THROW_WITH(write_output(dir.file("dangling"), "x"), DataError, "does not exist");
  EXPECT_FALSE(fs::exists(dir.file("nowhere")));
  fs::create_symlink("loop", dir.file("loop"));
  PN_EXPECT_THROW_WITH(write_output(dir.file("loop"), "x"), DataError, "too many levels of symbolic links");
}

/// Sets an environment variable for a scope and restores it.
class EnvFor {
 public:
  EnvFor(const char* name, const std::string& value) : name_(name) {
    const char* old = std::getenv(name);
    had_ = old != nullptr;
    if (had_) old_ = old;
    ::setenv(name, value.c_str(), 1);
  }
  ~EnvFor() {
    if (had_)
      ::setenv(name_, old_.c_str(), 1);
    else
      ::unsetenv(name_);
  }

 private:
  const char* name_;
  bool had_ = false;
  std::string old_;
};

// The private scratch folder of `view --run` and the ffmpeg reader: 0700, under $TMPDIR, gone with
// everything in it afterwards; a $TMPDIR that is no folder is one error naming the caller.
TEST(Output, PrivateTempDirIsPrivateAndRemovedWithItsFiles) {
  test::TempDir dir("privtmp");
  std::string path;
  {
    EnvFor env("TMPDIR", dir.path().string());
    const PrivateTempDir tmp("phonemenet-test", "the test");
    path = tmp.path();
    EXPECT_EQ(std::filesystem::path(path).parent_path(), dir.path());
    EXPECT_EQ(std::filesystem::path(path).filename().string().rfind("phonemenet-test-", 0), 0U) << path;
    struct stat st {};
    ASSERT_EQ(::stat(path.c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0700U);
    test::write_file(path + "/inside/file.txt", "x");
  }
  EXPECT_FALSE(std::filesystem::exists(path));
  test::write_file(dir.file("not_a_folder"), "x");
  EnvFor env("TMPDIR", dir.file("not_a_folder"));
  try {
    const PrivateTempDir tmp("phonemenet-test", "the test");
    ADD_FAILURE() << "made " << tmp.path();
  } catch (const DataError& e) {
    EXPECT_NE(std::string(e.what()).find("the test"), std::string::npos) << e.what();
  }
}

}  // namespace output_test
}  // namespace phonemenet
