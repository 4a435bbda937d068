// terrafe: terrain-adaptive learned dynamics and MPPI for ground robots.
#include <cstdio>
#include <exception>
#include <string>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/experiments/subprocess.h"

namespace terrafe::cli {
namespace {

std::string& StoredCommandLine() {
  static std::string line;
  return line;
}


}  // namespace

const std::string& CommandLine() { return StoredCommandLine(); }

void ThrowUsageError(const std::string& message) { throw CLI::ValidationError(message); }

std::string JsonErrorText(const std::exception& e) {
  const std::string text = e.what();
  const std::size_t tag_end = text.rfind("[json.exception.", 0) == 0 ? text.find("] ") : std::string::npos;
  return tag_end == std::string::npos ? text : text.substr(tag_end + 2);
}

nlohmann::json ReadJsonFile(const std::string& file) {
  // An options file is a few kB; the bound keeps /dev/zero or a log from being read whole.
  constexpr std::size_t kMaxBytes = std::size_t{1} << 20;
  const std::string text = ReadFileAtMost(file, kMaxBytes, "a JSON options file");
  try {
    return nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {
    throw InputError(file, 0, "", "not JSON: " + JsonErrorText(e));
  }
}

}  // namespace terrafe::cli

int main(int argc, char** argv) {
  // Line-buffered stdout also into a file or pipe: a job's log (reproduce/sweep --job,
  // Slurm) shows each line when it happens, not a buffer's worth hours later.
  std::setvbuf(stdout, nullptr, _IOLBF, BUFSIZ);
  std::string& line = terrafe::cli::StoredCommandLine();
  line = "terrafe";
  for (int i = 1; i < argc; ++i) line += " " + terrafe::experiments::ShellQuote(argv[i]);

  CLI::App app{
      "terrafe: learn terrain-spanning dynamics from driving logs, adapt them online by least squares, "
      "plan through them with MPPI.\nRun 'terrafe <command> --help' for a command's options."};
  app.footer(terrafe::cli::kExitStatusHelp);
  // CLI11's own usage errors carry the same prefix as every other error of terrafe.
  app.failure_message([](const CLI::App* a, const CLI::Error& e) {
    return "terrafe: error: " + CLI::FailureMessage::simple(a, e);
  });
  app.require_subcommand(1);
  app.set_version_flag("--version", "terrafe 0.1.0");
  terrafe::cli::RegisterCollect(app);
  terrafe::cli::RegisterData(app);
  terrafe::cli::RegisterTrain(app);
  terrafe::cli::RegisterEval(app);
  terrafe::cli::RegisterAdapt(app);
  terrafe::cli::RegisterNavigate(app);
  terrafe::cli::RegisterBench(app);
  terrafe::cli::RegisterPlot(app);
  terrafe::cli::RegisterKStep(app);
  terrafe::cli::RegisterCompare(app);
  terrafe::cli::RegisterReproduce(app);
  terrafe::cli::RegisterExport(app);
  terrafe::cli::RegisterSweep(app);
  // An empty --out would write into the current folder.
  const CLI::Validator non_empty_out(
      [](std::string& value) { return value.empty() ? std::string("must not be empty (the output folder)") : std::string(); },
      "");
  // Every command documents the exit statuses, refuses an empty --out and takes -q; a
  // command with no progress or status output of its own accepts -q as a no-op, so scripts
  // can pass it everywhere.
  const auto finish = [&non_empty_out](CLI::App* cmd) {
    cmd->footer(terrafe::cli::kExitStatusHelp);
    if (CLI::Option* out = cmd->get_option_no_throw("--out")) out->check(non_empty_out);
    if (cmd->get_subcommands({}).empty() && cmd->get_option_no_throw("--quiet") == nullptr) {
      cmd->add_flag("-q,--quiet")->description("Accepted on every command; this one prints only results, warnings and errors");
    }
  };
  for (CLI::App* cmd : app.get_subcommands({})) {
    finish(cmd);
    for (CLI::App* sub : cmd->get_subcommands({})) finish(sub);
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version end the parse with CLI11's exit code 0; everything else that
    // CLI11 (or a command's own option check) rejects is a usage error.
    const int code = app.exit(e);
    return code == 0 ? terrafe::cli::kExitOk : terrafe::cli::kExitUsage;
  } catch (const terrafe::OptionsError& e) {
    // Options out of range: a usage error.
    std::fprintf(stderr, "terrafe: error: %s\n", e.what());
    return terrafe::cli::kExitUsage;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "terrafe: error: %s\n", e.what());
    return terrafe::cli::kExitRuntime;
  }
  return terrafe::cli::kExitOk;
}
