// The skip report (tests/skip_report.h, tests/gtest_main.cc) and RDVO_REQUIRE_PREREQUISITE, checked by
// running this binary's own DISABLED_ child tests in a child process: a skip is listed with its reason and
// counted, "every case skipped" exits 77 (CTest: Skipped), a pass next to a skip exits 0, a failure exits 1,
// and under CI a missing prerequisite fails naming it. The children never run in the normal suite.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "tests/test_util.h"

namespace {

using rdvo::testing::RunCommand;

TEST(DISABLED_Child, Skips) { GTEST_SKIP() << "no frobnicator here"; }
TEST(DISABLED_Child, Passes) { EXPECT_EQ(1 + 1, 2); }
TEST(DISABLED_Child, Fails) { EXPECT_EQ(1 + 1, 3); }
TEST(DISABLED_Child, NeedsAPrerequisite) { RDVO_REQUIRE_PREREQUISITE(false, "the frobnicator package"); }

rdvo::testing::CommandResult Child(const std::string& filter, const std::string& env = "env -u CI") {
  const std::string self = std::filesystem::read_symlink("/proc/self/exe").string();
  return RunCommand(env + " '" + self + "' --gtest_also_run_disabled_tests --gtest_filter='DISABLED_Child." + filter +
                    "'");
}

TEST(SkipReport, AllSkippedExits77AndListsTheReason) {
  const auto r = Child("Skips");
  EXPECT_EQ(r.exit_code, 77) << r.output;
  EXPECT_NE(r.output.find("rdvo-test-skip: DISABLED_Child.Skips: no frobnicator here"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("rdvo-test-counts: passed 0 failed 0 skipped 1\n"), std::string::npos) << r.output;
}

TEST(SkipReport, APassNextToASkipExits0AndCountsBoth) {
  const auto r = Child("Skips:DISABLED_Child.Passes");
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("rdvo-test-counts: passed 1 failed 0 skipped 1\n"), std::string::npos) << r.output;
}

TEST(SkipReport, AFailureNextToASkipExits1) {
  const auto r = Child("Skips:DISABLED_Child.Fails");
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("rdvo-test-counts: passed 0 failed 1 skipped 1\n"), std::string::npos) << r.output;
}

TEST(SkipReport, AMissingPrerequisiteSkipsOutsideCiAndFailsUnderCi) {
  const auto dev = Child("NeedsAPrerequisite");
  EXPECT_EQ(dev.exit_code, 77) << dev.output;
  EXPECT_NE(dev.output.find("missing prerequisite: the frobnicator package"), std::string::npos) << dev.output;
  const auto ci = Child("NeedsAPrerequisite", "env CI=1");
  EXPECT_EQ(ci.exit_code, 1) << ci.output;
  EXPECT_NE(ci.output.find("CI is set, so this fails instead of skipping): the frobnicator package"), std::string::npos)
      << ci.output;
  EXPECT_NE(ci.output.find("rdvo-test-counts: passed 0 failed 1 skipped 0\n"), std::string::npos) << ci.output;
  // CI=0 / CI=false are "not CI".
  EXPECT_EQ(Child("NeedsAPrerequisite", "env CI=false").exit_code, 77);
}

}  // namespace
