// rdvo inspect: Print the contents of a shard, manifest or checkpoint.
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("inspect"); }
}  // namespace

RDVO_REGISTER_COMMAND("inspect", "Print the contents of a shard, manifest or checkpoint", "rdvo inspect SHARD|manifest.json|CKPT [--json] [--verify]", Run);
