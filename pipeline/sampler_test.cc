#include "pipeline/sampler.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <set>

namespace rdvo::pipeline {
namespace {

TEST(DistributedSamplerTest, EqualCountsAndFullCoverage) {
  for (int64_t size : {1, 7, 10, 12, 101}) {
    for (int world : {1, 2, 3, 4}) {
      std::multiset<int64_t> all;
      std::set<int64_t> unique;
      const int64_t per_rank = (size + world - 1) / world;
      for (int rank = 0; rank < world; ++rank) {
        DistributedSampler sampler(size, rank, world, /*seed=*/42, /*shuffle=*/true);
        sampler.SetEpoch(3);
        ASSERT_EQ(static_cast<int64_t>(sampler.Indices().size()), per_rank) << size << " " << world;
        EXPECT_EQ(sampler.NumPerRank(), per_rank);
        for (int64_t i : sampler.Indices()) {
          EXPECT_GE(i, 0);
          EXPECT_LT(i, size);
          all.insert(i);
          unique.insert(i);
        }
        EXPECT_EQ(sampler.StepsPerEpoch(2), (per_rank + 1) / 2);
      }
      // Union = everything; padding duplicates exactly world * per_rank - size entries.
      EXPECT_EQ(static_cast<int64_t>(unique.size()), size) << size << " " << world;
      EXPECT_EQ(static_cast<int64_t>(all.size()), world * per_rank);
      if (size % world == 0) EXPECT_EQ(all.size(), unique.size()) << "ranks must be disjoint";
    }
  }
}

TEST(DistributedSamplerTest, DeterministicPerEpochAndDifferentAcrossEpochs) {
  DistributedSampler a(50, 1, 2, 7, true), b(50, 1, 2, 7, true), other_seed(50, 1, 2, 8, true);
  a.SetEpoch(0);
  b.SetEpoch(0);
  EXPECT_EQ(a.Indices(), b.Indices());
  other_seed.SetEpoch(0);
  EXPECT_NE(a.Indices(), other_seed.Indices());
  const std::vector<int64_t> epoch0 = a.Indices();
  a.SetEpoch(1);
  EXPECT_NE(a.Indices(), epoch0);
  a.SetEpoch(0);
  EXPECT_EQ(a.Indices(), epoch0);
  // The permutation is the same for every rank: rank r holds perm[r], perm[r + world], ...
  const std::vector<int64_t> perm = a.Permutation(0);
  for (size_t k = 0; k < epoch0.size(); ++k) EXPECT_EQ(epoch0[k], perm[1 + 2 * k]);
  // A real shuffle: many elements move, and it is a permutation.
  int moved = 0;
  for (int64_t i = 0; i < 50; ++i) moved += perm[static_cast<size_t>(i)] != i;
  EXPECT_GT(moved, 40);
  std::vector<int64_t> sorted = perm;
  std::sort(sorted.begin(), sorted.end());
  for (int64_t i = 0; i < 50; ++i) EXPECT_EQ(sorted[static_cast<size_t>(i)], i);
}

TEST(DistributedSamplerTest, NoShuffleIsStridedIdentity) {
  DistributedSampler s(10, 2, 4, 0, false);
  s.SetEpoch(5);
  // perm = 0..9 padded to 12 by wrap-around: rank 2 gets 2, 6, 10 % 10 = 0.
  EXPECT_EQ(s.Indices(), (std::vector<int64_t>{2, 6, 0}));
  // Batches of 2 wrap within the rank's list: step 1 = {0, 2}.
  EXPECT_EQ(s.StepsPerEpoch(2), 2);
  EXPECT_EQ(s.BatchIndices(0, 2), (std::vector<int64_t>{2, 6}));
  EXPECT_EQ(s.BatchIndices(1, 2), (std::vector<int64_t>{0, 2}));
  EXPECT_THROW(s.BatchIndices(2, 2), std::out_of_range);
}

TEST(DistributedSamplerTest, PositionSerialisesAndRefusesMismatch) {
  DistributedSampler s(20, 0, 2, 99, true);
  SamplerPosition p;
  p.epoch = 3;
  p.step = 4;
  const nlohmann::json j = s.ToJson(p);
  EXPECT_EQ(s.PositionFromJson(nlohmann::json::parse(j.dump())), p);
  DistributedSampler other_world(20, 0, 4, 99, true), other_size(21, 0, 2, 99, true), other_seed(20, 0, 2, 98, true);
  EXPECT_THROW(other_world.PositionFromJson(j), std::runtime_error);
  EXPECT_THROW(other_size.PositionFromJson(j), std::runtime_error);
  EXPECT_THROW(other_seed.PositionFromJson(j), std::runtime_error);
  EXPECT_THROW(s.PositionFromJson(nlohmann::json{{"epoch", 1}}), std::runtime_error);
  // Next rolls over the epoch.
  SamplerPosition q{2, 4};
  EXPECT_EQ(q.Next(5), (SamplerPosition{3, 0}));
  EXPECT_EQ(q.Next(6), (SamplerPosition{2, 5}));
}

TEST(DistributedSamplerTest, RejectsBadArguments) {
  EXPECT_THROW(DistributedSampler(0, 0, 1, 0, true), std::invalid_argument);
  EXPECT_THROW(DistributedSampler(5, 2, 2, 0, true), std::invalid_argument);
  EXPECT_THROW(DistributedSampler(5, -1, 2, 0, true), std::invalid_argument);
  DistributedSampler s(5, 0, 1, 0, true);
  EXPECT_THROW(s.StepsPerEpoch(0), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::pipeline
