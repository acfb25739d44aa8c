// Subcommand registry of the `rdvo` binary. Each subcommand lives in apps/cmd_<name>.cc, defines its
// own gflags there and registers itself with RDVO_REGISTER_COMMAND; `rdvo CMD --help` prints only the
// flags defined in that file (plus the common ones from apps/common_flags.cc).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "model/precision.h"

namespace rdvo::cli {

struct Command {
  std::string name;     // e.g. "eval-depth"
  std::string summary;  // one line for `rdvo --help`
  std::string usage;    // synopsis printed by `rdvo CMD --help`
  std::string source_file;  // __FILE__ of the defining cmd_*.cc (selects the flags shown in help)
  std::function<int(int argc, char** argv)> run;  // argv[0] = "rdvo CMD", flags already parsed
};

// Registers a command; called from static initialisers in apps/cmd_*.cc.
bool RegisterCommand(Command command);
const std::vector<Command>& Commands();

// Records that the flag `name` (defined in apps/shared_flags.cc) is used by the comma-separated
// subcommands `users`, so their --help lists it.
bool RegisterSharedFlag(const char* name, const char* users);
bool IsSharedFlagUsedBy(const std::string& name, const std::string& command);

// Splits a flag value such as "a,b,,c" at `sep`, dropping empty items.
std::vector<std::string> SplitList(const std::string& s, char sep = ',');

// Used by subcommands that later issues fill in.
int NotImplemented(const std::string& name);

// Number of threads requested by --threads (0 = all cores divided by the MPI ranks on this node).
int RequestedThreads();
// Applies --threads to LibTorch (intra-op) and OpenMP; returns the value applied.
int ApplyThreads();

// --precision (one value) checked against this CPU (model::CheckPrecision: throws where bf16 cannot run);
// with `report`, its warning (bf16 emulated) goes to stderr as "<command>: warning: ...".
model::Precision PrecisionFromFlag(const std::string& command, bool report = true);

}  // namespace rdvo::cli

#define RDVO_CONCAT_INNER(a, b) a##b
#define RDVO_CONCAT(a, b) RDVO_CONCAT_INNER(a, b)
#define RDVO_REGISTER_COMMAND(NAME, SUMMARY, USAGE, FN)                                    \
  static const bool RDVO_CONCAT(rdvo_command_registered_, __LINE__) =                      \
      ::rdvo::cli::RegisterCommand(::rdvo::cli::Command{NAME, SUMMARY, USAGE, __FILE__, FN})
