// rdvo export: Write a checkpoint's weights as a Python-loadable name->tensor dict.
#include <gflags/gflags.h>

#include "apps/command.h"

namespace {
int Run(int argc, char** argv) { return rdvo::cli::NotImplemented("export"); }
}  // namespace

RDVO_REGISTER_COMMAND("export", "Write a checkpoint's weights as a Python-loadable name->tensor dict", "rdvo export --checkpoint CKPT --out FILE", Run);
