// rdvo preprocess: Read KITTI raw/odometry/image folders, select 0.3 m keyframes, write HDF5 shards.
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("preprocess"); }
}  // namespace

RDVO_REGISTER_COMMAND("preprocess", "Read KITTI raw/odometry/image folders, select 0.3 m keyframes, write HDF5 shards", "rdvo preprocess (--kitti-raw ROOT | --kitti-odom ROOT | --images DIR --calib FILE --poses FILE) --out DIR", Run);
