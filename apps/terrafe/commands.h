#pragma once
// Subcommands of the terrafe CLI. Each Register* adds one subcommand (with its
// options and --help) whose callback parses arguments and calls the library.

#include <CLI/CLI.hpp>

namespace terrafe::cli {

void RegisterCollect(CLI::App& app);
void RegisterData(CLI::App& app);
void RegisterTrain(CLI::App& app);
void RegisterEval(CLI::App& app);
void RegisterAdapt(CLI::App& app);
void RegisterNavigate(CLI::App& app);
void RegisterBench(CLI::App& app);
void RegisterPlot(CLI::App& app);
void RegisterKStep(CLI::App& app);
void RegisterReproduce(CLI::App& app);
void RegisterExport(CLI::App& app);

}  // namespace terrafe::cli
