#include "commands.h"

namespace terrafe::cli {

// Owned by the adaptation work (issue 4): `terrafe adapt-curve`, `terrafe adapt-switch`.
void RegisterAdapt(CLI::App& /*app*/) {}

}  // namespace terrafe::cli
