#include "pipeline/sampler.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <map>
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
      if (size % world == 0) {
        EXPECT_EQ(all.size(), unique.size()) << "ranks must be disjoint";
      }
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
  // Batches of 2: global steps of 8 positions. Step 0 = positions 2, 6 (the rank's list in order);
  // step 1 starts at 8: positions 10 and 14 are past the end and padded from the epoch's start.
  EXPECT_EQ(s.StepsPerEpoch(2), 2);
  EXPECT_EQ(s.BatchIndices(0, 2), (std::vector<int64_t>{2, 6}));
  EXPECT_EQ(s.BatchIndices(1, 2), (std::vector<int64_t>{0, 4}));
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

// The windows of a run through one epoch: steps of `first` until epoch position `switch_at` (rounded up
// to a step boundary), then steps of `second` to the end. Every window of every rank and micro-batch.
std::vector<int64_t> EpochWindows(const DistributedSampler& s, const GlobalBatch& first, int64_t switch_steps,
                                  const GlobalBatch& second, std::vector<std::vector<int64_t>>* steps = nullptr) {
  std::vector<int64_t> out;
  int64_t position = 0, k = 0;
  while (position < s.dataset_size()) {
    const GlobalBatch& g = k < switch_steps ? first : second;
    std::vector<int64_t> step;
    for (int64_t a = 0; a < g.accumulate; ++a)
      for (int r = 0; r < g.world; ++r)
        for (int64_t i : s.MicroBatchIndices(position, g, r, a)) step.push_back(i);
    // The union of the ranks' micro-batches is the global step's block, in position order up to layout.
    std::vector<int64_t> block = s.GlobalStepIndices(position, g), sorted_step = step;
    std::sort(block.begin(), block.end());
    std::sort(sorted_step.begin(), sorted_step.end());
    EXPECT_EQ(sorted_step, block) << "position " << position;
    out.insert(out.end(), step.begin(), step.end());
    if (steps) steps->push_back(sorted_step);
    position += g.size();
    ++k;
  }
  return out;
}

TEST(DistributedSamplerTest, ElasticResumeSeesEveryWindowOfTheEpochOnce) {
  // A run interrupted after k steps and resumed with another world size / batch / accumulation: the
  // windows before + after are the whole epoch, each exactly once, plus only the padding of the last
  // step (entries from the epoch's start, so that every batch is full).
  const std::vector<GlobalBatch> configs = {{1, 1, 1}, {2, 1, 1}, {1, 1, 2}, {2, 2, 1}, {3, 1, 2}, {4, 3, 1}, {1, 2, 3}};
  for (int64_t size : {7, 10, 44, 101}) {
    DistributedSampler s(size, 0, 1, /*seed=*/3, /*shuffle=*/true);
    s.SetEpoch(2);
    const std::vector<int64_t> perm = s.Permutation(2);
    for (const auto& first : configs) {
      for (const auto& second : configs) {
        for (int64_t k : {int64_t{0}, int64_t{1}, int64_t{3}}) {
          if (k * first.size() >= size) continue;
          const std::vector<int64_t> seen = EpochWindows(s, first, k, second);
          const int64_t start_last = k * first.size() + (StepsLeftInEpoch(size, k * first.size(), second.size()) - 1) * second.size();
          const int64_t padding = start_last + second.size() - size;
          ASSERT_EQ(static_cast<int64_t>(seen.size()), size + padding);
          std::map<int64_t, int> count;
          for (int64_t i : seen) ++count[i];
          ASSERT_EQ(static_cast<int64_t>(count.size()), size) << "every window of the epoch";
          // Once each, plus the padding positions [size, size + padding), which read perm[q % size]
          // (only the first `padding` entries, once more, unless a global step exceeds the epoch).
          for (int64_t p = 0; p < size; ++p)
            EXPECT_EQ(count[perm[static_cast<size_t>(p)]], 1 + (size + padding - 1 - p) / size)
                << "size " << size << " k " << k << " permutation entry " << p;
        }
      }
    }
  }
}

TEST(DistributedSamplerTest, SameGlobalBatchMeansTheSameStepsWhateverTheRankCount) {
  // world 2 x batch 1 == world 1 x accumulate 2 == world 1 x batch 2: the same windows in every global step.
  DistributedSampler s(23, 0, 1, 9, true);
  s.SetEpoch(4);
  std::vector<std::vector<int64_t>> a, b, c, d;
  EpochWindows(s, {2, 1, 1}, 100, {2, 1, 1}, &a);
  EpochWindows(s, {1, 1, 2}, 100, {1, 1, 2}, &b);
  EpochWindows(s, {1, 2, 1}, 100, {1, 2, 1}, &c);
  EpochWindows(s, {2, 1, 1}, 5, {1, 1, 2}, &d);  // 2 ranks, then resumed on 1 rank accumulating 2
  EXPECT_EQ(a.size(), 12u);
  EXPECT_EQ(a, b);
  EXPECT_EQ(a, c);
  EXPECT_EQ(a, d);
  EXPECT_EQ(StepsLeftInEpoch(23, 0, 2), 12);
  EXPECT_EQ(StepsLeftInEpoch(23, 10, 4), 4);
  EXPECT_EQ(StepsLeftInEpoch(23, 23, 4), 0);
  EXPECT_THROW(StepsLeftInEpoch(23, 0, 0), std::invalid_argument);
}

TEST(DistributedSamplerTest, ElasticLayoutWithoutAccumulationIsTheRanksStridedList) {
  // Accumulate 1: rank r's step k is entries [k B, (k + 1) B) of Indices() (all but the padded last step).
  for (int world : {1, 2, 3}) {
    for (int rank = 0; rank < world; ++rank) {
      DistributedSampler s(40, rank, world, 5, true);
      s.SetEpoch(1);
      const int64_t batch = 2;
      for (int64_t k = 0; k + 1 < s.StepsPerEpoch(batch); ++k) {
        const std::vector<int64_t> expected(s.Indices().begin() + k * batch, s.Indices().begin() + (k + 1) * batch);
        EXPECT_EQ(s.BatchIndices(k, batch), expected) << world << " " << rank << " " << k;
        EXPECT_EQ(s.MicroBatchIndices(k * batch * world, {world, batch, 1}, rank, 0), expected);
      }
      EXPECT_THROW(s.MicroBatchIndices(0, {world, batch, 1}, world, 0), std::out_of_range);
      EXPECT_THROW(s.MicroBatchIndices(40, {world, batch, 1}, rank, 0), std::out_of_range);
      EXPECT_THROW(s.MicroBatchIndices(0, {world, batch, 2}, rank, 2), std::out_of_range);
    }
  }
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
