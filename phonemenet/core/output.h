#pragma once
/// Every file the program writes for the user goes through here (DESIGN.md: one output helper).
///
/// What happens to `path`, decided before anything is written:
///   - a new name or a regular file: written complete or not at all (a temporary file in the same
///     folder, fsync, rename, fsync of the folder): a crash or a full disk leaves the old file or none;
///   - a FIFO, a terminal or a character device (/dev/stdout, /dev/null, a pipe from `>(...)`):
///     written into directly, never replaced by a regular file (an error of the device, such as
///     /dev/full's ENOSPC, is a DataError naming it);
///   - a folder, a block device or a socket: DataError naming the path, nothing written;
///   - a symbolic link: followed when the user named it (OutputLink::kFollow, the default for paths
///     from the command line): the file it points to is what gets written, by the rules above; a
///     link found inside an output folder the program fills (OutputLink::kReplace) is replaced as a
///     name and what it pointed to is left alone.
///
///   write_output("take.wav", bytes);                       // --wav take.wav
///   write_output_with("movie.mp4", [&](const std::string& tmp) { run_ffmpeg(tmp); });
#include <functional>
#include <string>

namespace phonemenet {

enum class OutputLink {
  kFollow,   ///< the user named this path: write what the link points to
  kReplace,  ///< a name inside an output folder: replace the link itself, never its target
};

enum class OutputKind {
  kFile,    ///< a new or regular file: replaced atomically
  kStream,  ///< a FIFO, terminal or character device: written into
};

/// How `path` will be written (the rules above), checked before any work. DataError naming the path
/// and `what` ("--wav", "align --out") for a folder, a block device, a socket, a link under kFollow
/// whose target's folder does not exist (no folders are made for a link), a link loop, or a parent
/// that is not a folder.
OutputKind check_output_path(const std::string& path, const std::string& what = "output",
                             OutputLink link = OutputLink::kFollow);

/// Writes `bytes` to `path` by the rules above. Creates the parent folder of a new file.
void write_output(const std::string& path, const std::string& bytes, OutputLink link = OutputLink::kFollow);

/// For writers that need a file name (libsndfile, ffmpeg): `write(tmp)` must leave a complete file at
/// `tmp` (in `path`'s folder); it is then renamed over `path`, or, for a stream, copied into it and
/// removed. When `write` throws, `tmp` is removed and `path` is untouched.
void write_output_with(const std::string& path, const std::function<void(const std::string& tmp)>& write,
                       OutputLink link = OutputLink::kFollow);

/// A new private scratch folder: mkdtemp (mode 0700, a name no other user can take first) of
/// PREFIX-XXXXXX in std::filesystem::temp_directory_path() ($TMPDIR, else /tmp), removed with all it
/// holds when this goes. DataError naming `what`, the folder and the reason when it cannot be made.
///
///   PrivateTempDir tmp("phonemenet-ffmpeg", path);  run(..., tmp.path() + "/audio.wav");
class PrivateTempDir {
 public:
  PrivateTempDir(const std::string& prefix, const std::string& what);
  ~PrivateTempDir();
  PrivateTempDir(const PrivateTempDir&) = delete;
  PrivateTempDir& operator=(const PrivateTempDir&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

}  // namespace phonemenet
