// The `rdvo` binary: `rdvo CMD [flags]`. See apps/command.h for how subcommands register.
#include <gflags/gflags.h>
#include <glog/logging.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <exception>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "apps/command.h"
#include "model/runtime.h"

DECLARE_string(precision);  // apps/shared_flags.cc

namespace rdvo::cli {
namespace {

std::vector<Command>& Registry() {
  static std::vector<Command> commands;
  return commands;
}

void PrintTopLevelHelp() {
  std::printf("rdvo %s: recurrent monocular depth + visual odometry (Wang, Pizer & Frahm, CVPR 2019)\n\n",
              RDVO_VERSION);
  std::printf("usage: rdvo CMD [--flags]    (rdvo CMD --help lists the flags of CMD)\n\ncommands:\n");
  std::vector<Command> sorted = Registry();
  std::sort(sorted.begin(), sorted.end(),
            [](const Command& a, const Command& b) { return a.name < b.name; });
  for (const Command& c : sorted) std::printf("  %-12s %s\n", c.name.c_str(), c.summary.c_str());
  std::printf("\ncommon flags: --v=N (glog verbosity), --threads=N, --logtostderr\n");
}

std::string Basename(const std::string& path) {
  const auto pos = path.find_last_of('/');
  return pos == std::string::npos ? path : path.substr(pos + 1);
}

void PrintCommandHelp(const Command& c) {
  std::printf("rdvo %s: %s\n\nusage: %s\n\nflags:\n", c.name.c_str(), c.summary.c_str(), c.usage.c_str());
  std::vector<gflags::CommandLineFlagInfo> flags;
  gflags::GetAllFlags(&flags);
  const std::string own = Basename(c.source_file);
  for (const auto& f : flags) {
    const std::string file = Basename(f.filename);
    const bool common = file == "common_flags.cc" || f.name == "v" ||
                        (file == "shared_flags.cc" && IsSharedFlagUsedBy(f.name, c.name));
    // `rdvo bench` spreads its flags over apps/cmd_bench*.cc.
    const bool same_command = file == own || (own.rfind("cmd_bench", 0) == 0 && file.rfind("cmd_bench", 0) == 0);
    if (!same_command && !common) continue;
    std::string dashed = f.name;
    std::replace(dashed.begin(), dashed.end(), '_', '-');
    std::printf("  --%s (%s)\n      %s\n      default: %s\n", dashed.c_str(), f.type.c_str(),
                f.description.c_str(), f.default_value.empty() ? "\"\"" : f.default_value.c_str());
  }
}

std::map<std::string, std::string>& SharedFlags() {
  static std::map<std::string, std::string> users;
  return users;
}

}  // namespace

std::vector<std::string> SplitList(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string item;
  for (char c : s + sep) {
    if (c != sep) {
      item.push_back(c);
    } else if (!item.empty()) {
      out.push_back(item);
      item.clear();
    }
  }
  return out;
}

bool RegisterSharedFlag(const char* name, const char* users) {
  SharedFlags()[name] = std::string(",") + users + ",";
  return true;
}

bool IsSharedFlagUsedBy(const std::string& name, const std::string& command) {
  const auto it = SharedFlags().find(name);
  return it != SharedFlags().end() && it->second.find("," + command + ",") != std::string::npos;
}

bool RegisterCommand(Command command) {
  Registry().push_back(std::move(command));
  return true;
}

const std::vector<Command>& Commands() { return Registry(); }

int NotImplemented(const std::string& name) {
  std::fprintf(stderr, "rdvo %s: not implemented yet\n", name.c_str());
  return 2;
}

}  // namespace rdvo::cli

int main(int argc, char** argv) {
  using rdvo::cli::Command;
  // Keep freed memory resident so training/inference steps stop page-faulting (model/runtime.h).
  rdvo::model::ConfigureAllocator();
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h") ||
      !std::strcmp(argv[1], "help")) {
    rdvo::cli::PrintTopLevelHelp();
    return argc < 2 ? 1 : 0;
  }
  if (!std::strcmp(argv[1], "--version")) {
    std::printf("rdvo %s\n", RDVO_VERSION);
    return 0;
  }
  const std::string name = argv[1];
  const Command* command = nullptr;
  for (const Command& c : rdvo::cli::Commands())
    if (c.name == name) command = &c;
  if (!command) {
    std::fprintf(stderr, "rdvo: unknown command '%s' (rdvo --help lists the commands)\n", name.c_str());
    return 1;
  }
  for (int i = 2; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--help") || !std::strcmp(argv[i], "-help") || !std::strcmp(argv[i], "-h")) {
      rdvo::cli::PrintCommandHelp(*command);
      return 0;
    }
  }
  // argv for the subcommand: "rdvo CMD" followed by the remaining arguments.
  std::string program = "rdvo " + name;
  std::vector<char*> args;
  args.push_back(program.data());
  // gflags names use underscores; rdvo's documented spelling uses dashes (--min-baseline). Normalise the
  // name part of every "--flag[=value]" argument.
  std::vector<std::string> normalised;
  normalised.reserve(argc);
  for (int i = 2; i < argc; ++i) {
    std::string a = argv[i];
    if (a.size() > 2 && a[0] == '-' && a[1] == '-') {
      // A flag name ends at '=' (or at a space: then this is the value of the previous flag, such as
      // bench learn's --train-args "--lr 1e-3 --w-fb 0", and only its leading word is touched).
      const size_t end = std::min({a.find('='), a.find(' '), a.size()});
      for (size_t k = 2; k < end; ++k)
        if (a[k] == '-') a[k] = '_';
    }
    normalised.push_back(std::move(a));
  }
  for (std::string& a : normalised) args.push_back(a.data());
  int sub_argc = static_cast<int>(args.size());
  char** sub_argv = args.data();
  gflags::SetUsageMessage(command->usage);
  gflags::SetVersionString(RDVO_VERSION);
  if (!getenv("GLOG_logtostderr") && !getenv("GLOG_log_dir")) FLAGS_logtostderr = true;
  gflags::ParseCommandLineFlags(&sub_argc, &sub_argv, /*remove_flags=*/true);
  // ATen's AVX-512 kernels for a bf16 run (model/runtime.h); --precision may be a list (`rdvo bench`).
  rdvo::model::ConfigureCpuCapability(FLAGS_precision.find("bf16") != std::string::npos);
  google::InitGoogleLogging(program.c_str());
  google::InstallFailureSignalHandler();
  // Commands report their own errors; this is the backstop for one that escapes (e.g. a bad --threads
  // checked before a command's try block): still one line and exit 1, never an abort.
  int rc = 1;
  try {
    rc = command->run(sub_argc, sub_argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: error: %s\n", program.c_str(), e.what());
    rc = 1;
  }
  gflags::ShutDownCommandLineFlags();
  return rc;
}
