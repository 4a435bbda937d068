#pragma once
// Running a helper program (gnuplot) without a shell: the arguments go to the program
// as they are, so quotes, `$(...)` or spaces in a path are never interpreted.

#include <string>
#include <vector>

namespace terrafe::experiments {

struct ProcessResult {
  int exit_code = -1;       // the program's exit status; 128 + signal if it was killed
  bool started = false;     // false: the program could not be run (not found, not executable)
  std::string start_error;  // why it could not be started (strerror text)
  std::string output;       // its stdout and stderr, interleaved
};

// Runs argv[0] (looked up in PATH) with argv[1..], feeds `input` on its standard input
// and waits for it. Never throws for a failing program; throws terrafe::Error only when
// the pipes cannot be created.
ProcessResult RunProcess(const std::vector<std::string>& argv, const std::string& input = {});

// One argument as a POSIX shell would need it to reproduce the same argv (for logs,
// printed command lines and generated job scripts): safe characters as they are, anything
// else in single quotes.
std::string ShellQuote(const std::string& arg);

}  // namespace terrafe::experiments
