// The main() of every MPI GoogleTest binary (rdvo_add_mpi_test adds this file): MPI init, every rank
// runs every test (they are collective), only rank 0 prints (with the skip report of tests/skip_report.h),
// and a failure on any rank fails the job.
#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <mpi.h>

#include "tests/skip_report.h"
#include "train/comm.h"

int main(int argc, char** argv) {
  at::set_num_threads(1);
  rdvo::train::MpiSession session(&argc, &argv, /*force_init=*/true);
  ::testing::InitGoogleTest(&argc, argv);
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
  auto* report = new rdvo::testing::SkipReport;  // owned by the listener list
  if (rank != 0) {
    delete listeners.Release(listeners.default_result_printer());
    delete report;
    report = nullptr;
  } else {
    listeners.Append(report);
  }
  int any = RUN_ALL_TESTS();
  MPI_Allreduce(MPI_IN_PLACE, &any, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  // Rank 0's report decides "all skipped" (every rank runs the same collective tests).
  int code = report ? report->ExitCode(any) : any;
  MPI_Bcast(&code, 1, MPI_INT, 0, MPI_COMM_WORLD);
  return code;
}
