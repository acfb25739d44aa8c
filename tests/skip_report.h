// Skips that read as skips: a GoogleTest listener shared by the test mains (tests/gtest_main.cc,
// train/mpi_gtest_main.cc). At the end of a test binary it prints one line per skipped test and a count line
//   rdvo-test-skip: Suite.Name: <the GTEST_SKIP message>
//   rdvo-test-counts: passed P failed F skipped S
// which .ci/run sums over the suite (scripts/test_summary.sh), and SkipExitCode() turns "every test that
// ran was skipped" into exit code 77, which CTest reports as "Skipped" (SKIP_RETURN_CODE, rdvo_add_test).
// A binary with some passes and some skips stays "Passed" in CTest; its skips are in the summary.
#pragma once

#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

namespace rdvo::testing {

class SkipReport : public ::testing::EmptyTestEventListener {
 public:
  static constexpr int kAllSkippedExitCode = 77;

  void OnTestEnd(const ::testing::TestInfo& info) override {
    const ::testing::TestResult& r = *info.result();
    if (r.Failed()) {
      ++failed_;
    } else if (r.Skipped()) {
      std::string message;
      for (int i = 0; i < r.total_part_count(); ++i)
        if (r.GetTestPartResult(i).skipped()) message += r.GetTestPartResult(i).message();
      for (char& c : message)
        if (c == '\n') c = ' ';
      skipped_.push_back(std::string(info.test_suite_name()) + "." + info.name() + ": " + message);
    } else {
      ++passed_;
    }
  }
  void OnTestProgramEnd(const ::testing::UnitTest&) override {
    for (const auto& s : skipped_) std::printf("rdvo-test-skip: %s\n", s.c_str());
    std::printf("rdvo-test-counts: passed %d failed %d skipped %zu\n", passed_, failed_, skipped_.size());
    std::fflush(stdout);
  }
  // RUN_ALL_TESTS()'s result, or 77 when it passed and every test that ran was skipped.
  int ExitCode(int run_all_tests_result) const {
    if (run_all_tests_result == 0 && passed_ == 0 && failed_ == 0 && !skipped_.empty()) return kAllSkippedExitCode;
    return run_all_tests_result;
  }

 private:
  int passed_ = 0, failed_ = 0;
  std::vector<std::string> skipped_;
};

}  // namespace rdvo::testing
