// rdvo bench: Measure speed and memory (model, train step, preprocess, inference).
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("bench"); }
}  // namespace

RDVO_REGISTER_COMMAND("bench", "Measure speed and memory (model, train step, preprocess, inference)", "rdvo bench WHAT [--config NAME]", Run);
