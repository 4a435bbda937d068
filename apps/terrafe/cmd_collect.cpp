#include "commands.h"

namespace terrafe::cli {

void RegisterCollect(CLI::App& app) {
  app.add_subcommand("collect", "Drive the simulated robot and write odom.csv/cmd_vel.csv logs (not built yet)");
}

}  // namespace terrafe::cli
