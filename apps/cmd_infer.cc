// rdvo infer: Stream a video or image folder through the nets: depth PNGs + trajectory.
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("infer"); }
}  // namespace

RDVO_REGISTER_COMMAND("infer", "Stream a video or image folder through the nets: depth PNGs + trajectory", "rdvo infer --checkpoint CKPT --input DIR|VIDEO|SHARD --out DIR", Run);
