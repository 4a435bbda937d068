// terrafe: terrain-adaptive learned dynamics and MPPI for ground robots.
#include <cstdio>
#include <exception>

#include <CLI/CLI.hpp>

#include "commands.h"
#include "terrafe/core/error.h"

int main(int argc, char** argv) {
  CLI::App app{
      "terrafe: learn terrain-spanning dynamics from driving logs, adapt them online by least squares, "
      "plan through them with MPPI.\nRun 'terrafe <command> --help' for a command's options."};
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
  terrafe::cli::RegisterReproduce(app);
  terrafe::cli::RegisterExport(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const terrafe::OptionsError& e) {
    // Options out of range: a usage error.
    std::fprintf(stderr, "terrafe: error: %s\n", e.what());
    return 2;
  } catch (const terrafe::Error& e) {
    std::fprintf(stderr, "terrafe: error: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "terrafe: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
