#pragma once
/// Running a helper program (the matplotlib plot scripts) without a shell: no quoting of paths,
/// the exit status as it is.
///
///   const int rc = run_program({"/usr/bin/python3", "plot.py", "a b.json"}, "plot.log");
#include <string>
#include <vector>

namespace phonemenet {

/// Runs argv[0] (a path, not searched on PATH) with the arguments, waits for it and returns its
/// exit status (128 + N when killed by signal N, 127 when it could not be started). stdout and
/// stderr go to `log_file` (truncated) when it is given, else they are inherited.
int run_program(const std::vector<std::string>& argv, const std::string& log_file = "");

}  // namespace phonemenet
