// The main() of every MPI GoogleTest binary (rdvo_add_mpi_test adds this file): MPI init, every rank
// runs every test (they are collective), only rank 0 prints, and a failure on any rank fails the job.
#include <ATen/Parallel.h>
#include <gtest/gtest.h>
#include <mpi.h>

#include "train/comm.h"

int main(int argc, char** argv) {
  at::set_num_threads(1);
  rdvo::train::MpiSession session(&argc, &argv, /*force_init=*/true);
  ::testing::InitGoogleTest(&argc, argv);
  int rank = 0;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  if (rank != 0) {
    auto& listeners = ::testing::UnitTest::GetInstance()->listeners();
    delete listeners.Release(listeners.default_result_printer());
  }
  int any = RUN_ALL_TESTS();
  MPI_Allreduce(MPI_IN_PLACE, &any, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
  return any;
}
