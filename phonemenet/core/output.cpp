// The one output helper (see output.h).
#include "phonemenet/core/output.h"

#include <climits>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <filesystem>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {

namespace fs = std::filesystem;

namespace output_detail {

struct Target {
  std::string path;  ///< what is written: the link's target under kFollow
  OutputKind kind = OutputKind::kFile;
};

std::string errno_text(int err) {
  return std::strerror(err);
}

/// The file a chain of symbolic links ends at (which may not exist yet). DataError for a loop.
std::string follow_links(const std::string& path, const std::string& what) {
  fs::path p(path);
  for (int hops = 0; hops < 40; ++hops) {
    struct stat ls {};
    if (::lstat(p.c_str(), &ls) != 0 || !S_ISLNK(ls.st_mode)) return p.string();
    std::error_code ec;
    const fs::path to = fs::read_symlink(p, ec);
    if (ec) throw DataError(what + " " + path + ": cannot read the symbolic link: " + ec.message());
    p = to.is_absolute() ? to : p.parent_path() / to;
  }
  throw DataError(what + " " + path + ": too many levels of symbolic links");
}

Target resolve(const std::string& path, const std::string& what, OutputLink link) {
  if (path.empty()) throw DataError(what + ": the output path is empty");
  Target t;
  t.path = path;
  struct stat ls {};
  if (::lstat(path.c_str(), &ls) == 0 && S_ISLNK(ls.st_mode)) {
    if (link == OutputLink::kReplace) return t;  // the name is replaced, the target left alone
    t.path = follow_links(path, what);
  }
  struct stat st {};
  if (::stat(t.path.c_str(), &st) != 0) {
    const int err = errno;
    if (err != ENOENT)
      throw DataError(what + " " + path + ": cannot use it as an output: " + errno_text(err));
    const fs::path parent = fs::path(t.path).parent_path();
    std::error_code ec;
    if (!parent.empty() && fs::exists(parent, ec) && !fs::is_directory(parent, ec))
      throw DataError(what + " " + path + ": " + parent.string() + " is not a folder");
    // A dangling link is written through only into a folder that exists (no folders made for it).
    if (t.path != path && !parent.empty() && !fs::is_directory(parent, ec))
      throw DataError(what + " " + path + ": is a symbolic link to " + t.path + ", whose folder " +
                      parent.string() + " does not exist");
    return t;
  }
  const std::string shown = t.path == path ? path : path + " (-> " + t.path + ")";
  if (S_ISREG(st.st_mode)) return t;
  if (S_ISFIFO(st.st_mode) || S_ISCHR(st.st_mode)) {
    t.kind = OutputKind::kStream;
    return t;
  }
  if (S_ISDIR(st.st_mode)) throw DataError(what + " " + shown + ": is a folder; give a file name");
  if (S_ISBLK(st.st_mode))
    throw DataError(what + " " + shown + ": is a block device; refusing to write to it");
  if (S_ISSOCK(st.st_mode)) throw DataError(what + " " + shown + ": is a socket; give a file name");
  throw DataError(what + " " + shown + ": is not a regular file; give a file name");
}

void write_all(int fd, const char* data, size_t n, const std::string& name) {
  size_t done = 0;
  while (done < n) {
    const ssize_t w = ::write(fd, data + done, n - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      throw DataError(name + ": write failed after " + std::to_string(done) + " of " + std::to_string(n) +
                      " bytes: " + errno_text(errno));
    }
    done += static_cast<size_t>(w);
  }
}

void write_stream(const std::string& path, const std::string& bytes, const std::string& shown) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_NOCTTY | O_CLOEXEC);
  if (fd < 0) throw DataError(shown + ": cannot open for writing: " + errno_text(errno));
  try {
    write_all(fd, bytes.data(), bytes.size(), shown);
  } catch (...) {
    ::close(fd);
    throw;
  }
  if (::close(fd) != 0 && errno != EINTR) throw DataError(shown + ": close failed: " + errno_text(errno));
}

void fsync_dir(const fs::path& dir) {
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) return;
  ::fsync(fd);
  ::close(fd);
}

/// A temporary name beside `target`, keeping its extension (ffmpeg and libsndfile read it).
std::string temp_beside(const fs::path& target) {
  static std::atomic<unsigned> counter{0};
  const std::string stem = target.stem().string();
  return (target.parent_path() / ("." + stem + ".partial-" + std::to_string(::getpid()) + "-" +
                                  std::to_string(counter++) + target.extension().string()))
      .string();
}

void fsync_file(const std::string& path, const std::string& shown) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw DataError(shown + ": cannot reopen the temporary file: " + errno_text(errno));
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0 && err != EINVAL) throw DataError(shown + ": fsync failed: " + errno_text(err));
}

/// Renames the finished temporary file over `target` (and syncs the folder).
void commit(const std::string& tmp, const std::string& target, const std::string& shown) {
  if (::rename(tmp.c_str(), target.c_str()) != 0) {
    const std::string why = errno_text(errno);
    ::unlink(tmp.c_str());
    throw DataError(shown + ": cannot move the finished file into place: " + why);
  }
  fsync_dir(fs::path(target).parent_path());
}

void make_parent(const std::string& target, const std::string& shown) {
  const fs::path parent = fs::path(target).parent_path();
  if (parent.empty()) return;
  std::error_code ec;
  fs::create_directories(parent, ec);
  if (ec) throw DataError(shown + ": cannot create the folder " + parent.string() + ": " + ec.message());
}

}  // namespace output_detail

OutputKind check_output_path(const std::string& path, const std::string& what, OutputLink link) {
  return output_detail::resolve(path, what, link).kind;
}

void write_output(const std::string& path, const std::string& bytes, OutputLink link) {
  using namespace output_detail;
  const Target t = resolve(path, "output", link);
  if (t.kind == OutputKind::kStream) return write_stream(t.path, bytes, path);
  make_parent(t.path, path);
  const std::string tmp = temp_beside(t.path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw DataError(path + ": cannot create a temporary file beside it: " + errno_text(errno));
  try {
    write_all(fd, bytes.data(), bytes.size(), path);
    if (::fsync(fd) != 0 && errno != EINVAL) throw DataError(path + ": fsync failed: " + errno_text(errno));
  } catch (...) {
    ::close(fd);
    ::unlink(tmp.c_str());
    throw;
  }
  if (::close(fd) != 0) {
    const std::string why = errno_text(errno);
    ::unlink(tmp.c_str());
    throw DataError(path + ": close failed: " + why);
  }
  commit(tmp, t.path, path);
}

void write_output_with(const std::string& path, const std::function<void(const std::string& tmp)>& write,
                       OutputLink link) {
  using namespace output_detail;
  const Target t = resolve(path, "output", link);
  std::string tmp;
  if (t.kind == OutputKind::kStream) {
    std::error_code ec;
    const fs::path dir = fs::temp_directory_path(ec);
    tmp = temp_beside((ec ? fs::path("/tmp") : dir) / ("phonemenet" + fs::path(path).extension().string()));
  } else {
    make_parent(t.path, path);
    tmp = temp_beside(t.path);
  }
  try {
    write(tmp);
    struct stat st {};
    if (::lstat(tmp.c_str(), &st) != 0 || !S_ISREG(st.st_mode))
      throw DataError(path + ": the writer left no file at " + tmp);
    if (t.kind == OutputKind::kStream) {
      const std::string bytes = read_file_bytes(tmp);
      ::unlink(tmp.c_str());
      write_stream(t.path, bytes, path);
      return;
    }
    fsync_file(tmp, path);
  } catch (...) {
    ::unlink(tmp.c_str());
    throw;
  }
  commit(tmp, t.path, path);
}

PrivateTempDir::PrivateTempDir(const std::string& prefix, const std::string& what) {
  std::error_code ec;
  const std::filesystem::path base = std::filesystem::temp_directory_path(ec);
  if (ec) throw DataError(what + ": no temporary folder ($TMPDIR or /tmp): " + ec.message());
  std::string pattern = (base / (prefix + "-XXXXXX")).string();
  if (::mkdtemp(pattern.data()) == nullptr)
    throw DataError(what + ": cannot make a temporary folder in " + base.string() + ": " +
                    std::strerror(errno));
  path_ = pattern;
}

PrivateTempDir::~PrivateTempDir() {
  std::error_code ec;
  std::filesystem::remove_all(path_, ec);
}

}  // namespace phonemenet
