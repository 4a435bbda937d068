#pragma once
// Subcommands of the terrafe CLI. Each Register* adds one subcommand (with its
// options and --help) whose callback parses arguments and calls the library.

#include <exception>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json_fwd.hpp>

namespace terrafe::cli {

// Exit statuses of every command.
inline constexpr int kExitOk = 0;
inline constexpr int kExitRuntime = 1;  // bad input file, failed run
inline constexpr int kExitUsage = 2;    // unknown, missing or invalid option
inline constexpr const char* kExitStatusHelp =
    "Exit status: 0 success, 1 runtime error (unreadable or invalid input file, failed run), "
    "2 usage error (unknown, missing or invalid option).";

// The command line of this process, shell-quoted (recorded in reports).
const std::string& CommandLine();

// Rejects the command's options (exit status 2, with CLI11's "Run with --help" hint).
// Call it before any work or output.
[[noreturn]] void ThrowUsageError(const std::string& message);

// The JSON of an input file given by a flag (--config, --mppi, --critics): a regular file
// of at most 1 MiB. Not JSON: an InputError "<file>: not JSON: parse error at line 3,
// column 7: ..." (exit status 1).
nlohmann::json ReadJsonFile(const std::string& file);

// nlohmann::json's message without its "[json.exception.type_error.302] " tag.
std::string JsonErrorText(const std::exception& e);

// `-q,--quiet` on `cmd`: no progress bars and no status messages (results, warnings and
// errors still print).
inline CLI::Option* AddQuietFlag(CLI::App* cmd, bool& quiet,
                                 const std::string& help = "No progress bars or status messages (results, warnings "
                                                           "and errors still print)") {
  return cmd->add_flag("-q,--quiet", quiet, help);
}

void RegisterCollect(CLI::App& app);
void RegisterData(CLI::App& app);
void RegisterTrain(CLI::App& app);
void RegisterEval(CLI::App& app);
void RegisterAdapt(CLI::App& app);
void RegisterNavigate(CLI::App& app);
void RegisterBench(CLI::App& app);
void RegisterBenchTrain(CLI::App& bench);  // `terrafe bench train` (cmd_bench_train.cpp)
void RegisterPlot(CLI::App& app);
void RegisterKStep(CLI::App& app);
void RegisterCompare(CLI::App& app);
void RegisterReproduce(CLI::App& app);
void RegisterExport(CLI::App& app);
void RegisterSweep(CLI::App& app);

}  // namespace terrafe::cli
