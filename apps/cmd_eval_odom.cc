// rdvo eval-odom: Score a trajectory with the KITTI odometry devkit metrics, ATE and RPE.
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("eval-odom"); }
}  // namespace

RDVO_REGISTER_COMMAND("eval-odom", "Score a trajectory with the KITTI odometry devkit metrics, ATE and RPE", "rdvo eval-odom --gt FILE --pred FILE [--align none|scale|6dof|7dof]", Run);
