// rdvo export: Write a checkpoint's weights as a Python-loadable name->tensor dict.
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>

#include "apps/command.h"
#include "model/checkpoint.h"
#include "model/export.h"
#include "model/summary.h"

// --checkpoint (model checkpoint directory) and --out (output file) are defined in apps/shared_flags.cc.
DECLARE_string(checkpoint);
DECLARE_string(out);

namespace {

int Run(int argc, char** argv) {
  if (FLAGS_checkpoint.empty() || FLAGS_out.empty()) {
    std::fprintf(stderr, "rdvo export: --checkpoint DIR and --out FILE are required\n");
    return 1;
  }
  if (argc > 1) {
    std::fprintf(stderr, "rdvo export: unexpected argument '%s'\n", argv[1]);
    return 1;
  }
  try {
    const rdvo::model::LoadedModel m = rdvo::model::LoadModel(FLAGS_checkpoint);
    rdvo::model::ExportForPython(FLAGS_out, m.depth, m.pose);
    const auto dict = rdvo::model::NamedTensors(m.depth, m.pose);
    std::printf("wrote %s: %zu tensors; %s\n", FLAGS_out.c_str(), dict.size(),
                rdvo::model::ParameterSummary(m.config).c_str());
    std::printf("python: d = torch.load('%s')  # keys depth.* / pose.*, see bench/model_ref.py\n", FLAGS_out.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo export: %s\n", e.what());
    return 1;
  }
  return 0;
}

}  // namespace

RDVO_REGISTER_COMMAND("export", "Write a checkpoint's weights as a Python-loadable name->tensor dict",
                      "rdvo export --checkpoint CKPT --out FILE", Run);
