// The main() of every single-process GoogleTest binary (rdvo_add_test): GoogleTest's own, plus the skip
// report of tests/skip_report.h (skips listed, exit 77 when everything skipped).
#include <gtest/gtest.h>

#include "tests/skip_report.h"

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  auto* report = new rdvo::testing::SkipReport;  // owned by GoogleTest's listener list
  ::testing::UnitTest::GetInstance()->listeners().Append(report);
  return report->ExitCode(RUN_ALL_TESTS());
}
