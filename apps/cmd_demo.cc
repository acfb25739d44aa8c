// rdvo demo: Run the whole mission on a synthetic scene: synth, preprocess, 2-rank training, infer, eval.
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("demo"); }
}  // namespace

RDVO_REGISTER_COMMAND("demo", "Run the whole mission on a synthetic scene: synth, preprocess, 2-rank training, infer, eval", "rdvo demo [--out DIR]", Run);
