#pragma once
/// Running a helper program (the matplotlib plot scripts) without a shell: no quoting of paths,
/// the exit status as it is; and the bundled Python scripts through it.
///
///   const int rc = run_program({"/usr/bin/python3", "plot.py", "a b.json"}, "plot.log");
#include <string>
#include <vector>

namespace phonemenet {

/// Runs argv[0] (a path, not searched on PATH) with the arguments, waits for it and returns its
/// exit status (128 + N when killed by signal N, 127 when it could not be started). stdout and
/// stderr go to `log_file` (truncated) when it is given, else they are inherited.
int run_program(const std::vector<std::string>& argv, const std::string& log_file = "");

/// A Python script bundled in the binary (core/resources.h: `name` such as "scripts/plot_runs.py"),
/// written to the path `script` (write_output, OutputLink::kReplace) and run as
/// `python script args...` (run_program; stdout and stderr to `log_file` when given). The script is
/// removed afterwards, also when writing or running throws, unless `keep` (a figures folder keeps its
/// script so its user can run it again). Returns the exit status.
int run_bundled_script(const std::string& python, const std::string& name, const std::string& script,
                       const std::vector<std::string>& args, const std::string& log_file = "",
                       bool keep = false);

/// run_bundled_script with the script written to a new private temporary file (mkstemp in
/// std::filesystem::temp_directory_path(): $TMPDIR, else /tmp), removed afterwards. DataError when no
/// temporary file can be made.
int run_bundled_script_in_temp(const std::string& python, const std::string& name,
                               const std::vector<std::string>& args, const std::string& log_file = "");

/// The path of this executable (/proc/self/exe resolved, any length), for re-executing it or finding
/// what was installed beside it. DataError naming the reason when it cannot be read.
std::string executable_path();

/// The Python that runs the bundled scripts: $PHONEMENET_PYTHON when it is set and not empty, else
/// /usr/bin/python3 (Debian's, with the numpy and matplotlib scripts/setup.sh installs).
std::string scripts_python();

}  // namespace phonemenet
