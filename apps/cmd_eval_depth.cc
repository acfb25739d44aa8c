// rdvo eval-depth: Score predicted depth with the Eigen protocol.
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("eval-depth"); }
}  // namespace

RDVO_REGISTER_COMMAND("eval-depth", "Score predicted depth with the Eigen protocol", "rdvo eval-depth --pred DIR --gt DIR [--json]", Run);
