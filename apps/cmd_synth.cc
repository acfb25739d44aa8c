// rdvo synth: Render a synthetic textured scene with exact depth and poses (KITTI odometry layout).
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("synth"); }
}  // namespace

RDVO_REGISTER_COMMAND("synth", "Render a synthetic textured scene with exact depth and poses (KITTI odometry layout)", "rdvo synth --out DIR [--frames N] [--seed S]", Run);
