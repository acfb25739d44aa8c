// The rdvo binary's command-line surface: help lists every subcommand, per-command help shows that
// command's flags, unknown commands and flags fail with a clear message.
#include <gtest/gtest.h>

#include "tests/test_util.h"

namespace rdvo::testing {
namespace {

TEST(Cli, TopLevelHelpListsAllSubcommands) {
  const CommandResult r = RunCommand(RdvoBin() + " --help");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  for (const char* cmd : {"preprocess", "inspect", "train", "infer", "eval-depth", "eval-odom", "synth",
                          "demo", "bench", "export"})
    EXPECT_NE(r.output.find(std::string("  ") + cmd + " "), std::string::npos) << cmd << "\n" << r.output;
}

TEST(Cli, UnknownCommandFails) {
  const CommandResult r = RunCommand(RdvoBin() + " frobnicate");
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("unknown command 'frobnicate'"), std::string::npos) << r.output;
}

TEST(Cli, CommandHelpShowsItsOwnFlagsOnly) {
  const CommandResult r = RunCommand(RdvoBin() + " eval-odom --help");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("usage: rdvo eval-odom"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("--threads"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("--kitti-raw "), std::string::npos) << "preprocess flags leaked:\n" << r.output;
}

TEST(Cli, UnknownFlagFails) {
  const CommandResult r = RunCommand(RdvoBin() + " eval-depth --no-such-flag=1");
  EXPECT_NE(r.exit_code, 0);
  // gflags names the flag in its underscore spelling.
  EXPECT_NE(r.output.find("unknown command line flag 'no_such_flag'"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace rdvo::testing

namespace rdvo::testing {
namespace {

TEST(Cli, DashedFlagNamesAreAccepted) {
  // --train-steps is defined as train_steps; the dashed spelling must reach the same flag.
  const CommandResult r = RunCommand(RdvoBin() + " demo --train-steps=0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--train-steps must be >= 1"), std::string::npos) << r.output;
  const CommandResult help = RunCommand(RdvoBin() + " demo --help");
  EXPECT_NE(help.output.find("--kitti-raw "), std::string::npos) << help.output;
}

}  // namespace
}  // namespace rdvo::testing
