#include "commands.h"

namespace terrafe::cli {

// Owned by the control work (issue 5): `terrafe bench mppi|rollout`.
void RegisterBench(CLI::App& /*app*/) {}

}  // namespace terrafe::cli
