#include "phonemenet/core/process.h"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/resources.h"

namespace phonemenet {

int run_program(const std::vector<std::string>& argv_in, const std::string& log_file) {
  if (argv_in.empty()) return 127;
  std::vector<std::string> args = argv_in;
  std::vector<char*> argv;
  for (auto& s : args) argv.push_back(s.data());
  argv.push_back(nullptr);
  std::fflush(stdout);
  std::fflush(stderr);
  const pid_t pid = ::fork();
  if (pid < 0) return 127;
  if (pid == 0) {
    if (!log_file.empty()) {
      const int fd = ::open(log_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
      if (fd >= 0) {
        ::dup2(fd, 1);
        ::dup2(fd, 2);
      }
    }
    ::execv(argv[0], argv.data());
    std::fprintf(stderr, "cannot run %s\n", argv[0]);
    std::_Exit(127);
  }
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0) {
    if (errno != EINTR) return 127;
  }
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return 127;
}

int run_bundled_script(const std::string& python, const std::string& name, const std::string& script,
                       const std::vector<std::string>& args, const std::string& log_file, bool keep) {
  auto remove = [&] {
    std::error_code ec;
    if (!keep) std::filesystem::remove(script, ec);
  };
  int rc = 127;
  try {
    write_output(script, std::string(resource(name)), OutputLink::kReplace);
    std::vector<std::string> argv = {python, script};
    argv.insert(argv.end(), args.begin(), args.end());
    rc = run_program(argv, log_file);
  } catch (...) {
    remove();
    throw;
  }
  remove();
  return rc;
}

int run_bundled_script_in_temp(const std::string& python, const std::string& name,
                               const std::vector<std::string>& args, const std::string& log_file) {
  std::string tmpl = (std::filesystem::temp_directory_path() / "phonemenet_script_XXXXXX").string();
  const int fd = ::mkstemp(tmpl.data());
  if (fd < 0)
    throw DataError("cannot create a temporary file for " + name + " (" + tmpl +
                    "): " + std::strerror(errno));
  ::close(fd);
  return run_bundled_script(python, name, tmpl, args, log_file);  // removes it, also when it throws
}

std::string executable_path() {
  std::error_code ec;
  const std::filesystem::path exe = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec || exe.empty())
    throw DataError("cannot read /proc/self/exe (the path of this executable): " + ec.message());
  return exe.string();
}

std::string scripts_python() {
  const char* env = std::getenv("PHONEMENET_PYTHON");
  return env != nullptr && *env != '\0' ? env : "/usr/bin/python3";
}

}  // namespace phonemenet
