// rdvo train: Train DepthNet + PoseNet (run under mpirun for data parallelism).
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("train"); }
}  // namespace

RDVO_REGISTER_COMMAND("train", "Train DepthNet + PoseNet (run under mpirun for data parallelism)", "mpirun -np R rdvo train --data DIR --out DIR", Run);
