// The communicator as a single rank (no mpirun): no MPI calls, same synchroniser semantics.
#include "train/comm.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

namespace rdvo::train {
namespace {

TEST(CommSingleRank, SynchronizerKeepsGradientsAndFlagsNonFinite) {
  torch::set_num_threads(1);
  ASSERT_FALSE(LaunchedByMpi()) << "run this test without mpirun";
  MpiSession session(nullptr, nullptr);
  Communicator comm;
  EXPECT_EQ(comm.world(), 1);
  EXPECT_EQ(comm.rank(), 0);
  EXPECT_FALSE(comm.uses_mpi());
  torch::nn::Linear lin(3, 2);
  torch::nn::BatchNorm1d bn(2);
  auto [params, buffers] = GradientSynchronizer::CollectState({lin.ptr().get(), bn.ptr().get()});
  EXPECT_EQ(params.size(), 4u);   // weight, bias of each
  EXPECT_EQ(buffers.size(), 2u);  // running mean/var (num_batches_tracked is an integer)
  GradientSynchronizer sync(params, buffers, 2, comm);
  EXPECT_EQ(sync.size(), (6 + 2 + 2 + 2) + (2 + 2) + 2 + 3);  // grads | BN buffers | scalars | flags
  const float* data = sync.data_ptr_at_construction();

  auto y = bn(lin(torch::ones({4, 3}))).sum();
  y.backward();
  const auto g0 = lin->weight.grad().clone();
  auto r = sync.Synchronize({1.5, -2.0}, false, false);
  EXPECT_FALSE(r.skip);
  EXPECT_FALSE(r.stop);
  EXPECT_FALSE(r.checkpoint);
  EXPECT_DOUBLE_EQ(r.scalars[0], 1.5);
  EXPECT_DOUBLE_EQ(r.scalars[1], -2.0);
  EXPECT_TRUE(torch::equal(lin->weight.grad(), g0));
  EXPECT_EQ(sync.flat().data_ptr<float>(), data);  // the buffer is allocated once

  lin->bias.mutable_grad().fill_(std::nanf(""));
  r = sync.Synchronize({0.0, 0.0}, false, true);
  EXPECT_TRUE(r.skip);
  EXPECT_EQ(r.non_finite_ranks, 1);
  EXPECT_TRUE(r.stop);
  EXPECT_FALSE(r.checkpoint);
  EXPECT_EQ(lin->weight.grad().abs().sum().item<float>(), 0.0f);  // skipped step: zero gradients
  r = sync.Synchronize({std::nan(""), 0.0}, true, false, true);
  EXPECT_TRUE(r.skip);
  EXPECT_FALSE(r.stop);
  EXPECT_TRUE(r.checkpoint);
  EXPECT_EQ(sync.flat().data_ptr<float>(), data);
}

}  // namespace
}  // namespace rdvo::train
