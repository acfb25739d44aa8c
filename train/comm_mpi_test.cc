// The communicator under mpirun -np 2: broadcast, the fused allreduce average, agreed skip/stop.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "train/comm.h"

namespace rdvo::train {
namespace {

TEST(CommMpi, TwoRanks) {
  Communicator comm;
  ASSERT_TRUE(comm.uses_mpi());
  ASSERT_EQ(comm.world(), 2);
}

TEST(CommMpi, BroadcastModuleCopiesParametersAndBuffersFromRoot) {
  Communicator comm;
  torch::manual_seed(100 + comm.rank());  // different init per rank
  torch::nn::Linear lin(5, 3);
  torch::nn::BatchNorm1d bn(3);
  bn->running_mean.fill_(static_cast<float>(comm.rank() + 1));
  comm.BroadcastModule(*lin);
  comm.BroadcastModule(*bn);
  torch::manual_seed(100);
  torch::nn::Linear ref(5, 3);
  EXPECT_TRUE(torch::equal(lin->weight, ref->weight));
  EXPECT_TRUE(torch::equal(lin->bias, ref->bias));
  EXPECT_EQ(bn->running_mean[0].item<float>(), 1.0f);
  std::string s = comm.is_root() ? "hello from root" : "x";
  comm.BroadcastString(s);
  EXPECT_EQ(s, "hello from root");
}

TEST(CommMpi, FusedAllreduceAveragesGradientsBuffersAndScalars) {
  Communicator comm;
  const float r = static_cast<float>(comm.rank());
  auto a = torch::zeros({1000}, torch::requires_grad());
  auto b = torch::zeros({3, 7}, torch::requires_grad());
  a.mutable_grad() = torch::full({1000}, r + 1.0f);            // 1, 2 -> 1.5
  b.mutable_grad() = torch::arange(21, torch::kFloat).view({3, 7}) * (r + 1.0f);  // k, 2k -> 1.5k
  auto buf = torch::full({4}, 10.0f * (r + 1));                // 10, 20 -> 15
  // A tiny chunk forces many allreduce calls over the same flat buffer.
  GradientSynchronizer sync({a, b}, {buf}, 1, comm, /*chunk=*/97);
  auto res = sync.Synchronize({r * 4.0}, false, false);        // 0, 4 -> 2
  EXPECT_FALSE(res.skip);
  EXPECT_FALSE(res.stop);
  EXPECT_TRUE(torch::allclose(a.grad(), torch::full({1000}, 1.5f)));
  EXPECT_TRUE(torch::equal(b.grad(), torch::arange(21, torch::kFloat).view({3, 7}) * 1.5f));
  EXPECT_TRUE(torch::equal(buf, torch::full({4}, 15.0f)));
  EXPECT_DOUBLE_EQ(res.scalars[0], 2.0);
}

TEST(CommMpi, NonFiniteOnOneRankSkipsOnAll) {
  Communicator comm;
  auto a = torch::zeros({10}, torch::requires_grad());
  a.mutable_grad() = torch::ones({10});
  if (comm.rank() == 1) a.mutable_grad()[3] = std::numeric_limits<float>::infinity();
  GradientSynchronizer sync({a}, {}, 0, comm);
  auto res = sync.Synchronize({}, false, comm.rank() == 0);
  EXPECT_TRUE(res.skip);
  EXPECT_EQ(res.non_finite_ranks, 1);
  EXPECT_TRUE(res.stop);  // requested by rank 0 only, seen by both
  EXPECT_FALSE(res.checkpoint);
  EXPECT_EQ(a.grad().abs().sum().item<float>(), 0.0f);
  // A non-finite loss flagged without bad gradients also skips.
  a.mutable_grad().fill_(1.0f);
  res = sync.Synchronize({}, comm.rank() == 0, false, comm.rank() == 0);
  EXPECT_TRUE(res.skip);
  EXPECT_FALSE(res.stop);
  EXPECT_TRUE(res.checkpoint);  // rank 0's checkpoint timer, seen by both
  EXPECT_EQ(comm.AnyRank(comm.rank() == 1), true);
  EXPECT_EQ(comm.AnyRank(false), false);
  EXPECT_EQ(comm.MaxOverRanks(comm.rank() * 3.0), 3.0);
}

TEST(CommMpi, AverageBuffers) {
  Communicator comm;
  torch::nn::BatchNorm2d bn(2);
  bn->running_var.fill_(comm.rank() == 0 ? 1.0f : 3.0f);
  comm.AverageBuffers(*bn);
  EXPECT_TRUE(torch::equal(bn->running_var, torch::full({2}, 2.0f)));
}

}  // namespace
}  // namespace rdvo::train
