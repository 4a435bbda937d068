#include "commands.h"

namespace terrafe::cli {

// Owned by the control work (issue 5): `terrafe navigate`.
void RegisterNavigate(CLI::App& /*app*/) {}

}  // namespace terrafe::cli
