#pragma once
// Other programs the `mas` command runs: a child process without a shell, and the Python and
// scripts/plot.py that draw figures.

#include <filesystem>
#include <string>
#include <vector>

namespace mas {

// Runs program (a path, or a name looked up in PATH) with args (no shell: nothing in them is
// interpreted) and waits; returns its exit status, or 128 + the signal that ended it.
// Output::kDiscard sends its stdout and stderr to /dev/null.
enum class Output { kInherit, kDiscard };
int run_program(const std::string& program, const std::vector<std::string>& args,
                Output output = Output::kInherit);

// The python that runs scripts/plot.py: $MAS_PYTHON if set, else the first of PATH's python3
// and /usr/bin/python3 that imports matplotlib. Throws naming what to install otherwise.
std::string find_python();

// scripts/plot.py: in a folder above the executable, else in the source tree the binary was
// built from. Throws naming both places if neither has it.
std::filesystem::path find_plot_script(const std::filesystem::path& executable = "/proc/self/exe");

}  // namespace mas
