// Elastic resume (issue 17), end to end through the CLI: `rdvo train` under mpirun with one world size,
// stopped mid-epoch, resumed with another.
//  - The windows: every step logs its global step's dataset indices (--log-windows); the steps before +
//    after the resume are, step by step, the uninterrupted run's (same global batch), and the
//    interrupted epoch reads every window exactly once.
//  - The weights: with the global batch kept (auto --accumulate) the final weights equal the
//    uninterrupted run's to a float tolerance (not bit for bit: the sums run in another order). The
//    nets use batch norm (--norm batch) so that the running statistics' handling under accumulation
//    is part of what is compared.
//  - A different global batch is refused, or taken with a stated learning-rate rule.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "model/checkpoint.h"
#include "tests/test_util.h"
#include "train/checkpoint_dir.h"

namespace rdvo {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::RdvoBin;
using testing::RunCommand;
using testing::TempDir;

std::string Q(const fs::path& p) { return "'" + p.string() + "'"; }

// 2 sequences x 24 frames at 32x104, 3-frame windows: 44 windows; with a global batch of 2, 22 steps
// per epoch. Runs of 26 steps cross an epoch boundary; the interruption is at step 9 (mid-epoch).
constexpr int64_t kWindows = 44, kSteps = 26, kStopAt = 9;

class ElasticTest : public ::testing::Test {
 protected:
  void SetUp() override {
    RDVO_REQUIRE_PREREQUISITE(fs::exists(RdvoBin()), "the rdvo binary at " + RdvoBin());
    const auto made = testing::MakeTinySynthShards(tmp_.path(), tmp_ / "shards");
    ASSERT_EQ(made.exit_code, 0) << made.output;
  }

  // `rdvo train` on `ranks` ranks (tiny nets with batch norm, 1 thread per rank).
  testing::CommandResult Train(int ranks, const fs::path& out, int64_t max_steps, const std::string& extra = "") {
    const std::string cmd =
        "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1 mpirun -np " +
        std::to_string(ranks) + " --oversubscribe --bind-to none -x OMP_NUM_THREADS " + RdvoBin() +
        " train --data " + Q(tmp_ / "shards") + " --out " + Q(out) +
        " --config tiny --norm batch --threads 1 --epochs 100 --seed 5 --lr 1e-3 --log-windows --log_every 0"
        " --max_steps " + std::to_string(max_steps) + " " + extra;
    return RunCommand(cmd);
  }

  TempDir tmp_{"rdvo-elastic"};
};

struct RunLog {
  std::vector<std::vector<int64_t>> steps;  // each global step's windows, sorted
  std::vector<json> events;
  std::vector<double> lr;
};

RunLog ReadRun(const fs::path& out) {
  RunLog r;
  for (const json& line : testing::JsonLines(out / "metrics.jsonl")) {
    if (line.contains("event")) {
      r.events.push_back(line);
      continue;
    }
    if (!line.contains("windows")) continue;  // validation lines
    const int64_t step = line.at("step").get<int64_t>();
    EXPECT_EQ(step, static_cast<int64_t>(r.steps.size()) + 1) << "metrics.jsonl steps out of order: " << line;
    auto w = line.at("windows").get<std::vector<int64_t>>();
    std::sort(w.begin(), w.end());
    r.steps.push_back(w);
    r.lr.push_back(line.at("lr").get<double>());
  }
  return r;
}

// The windows of steps [first, last) (0-based), each counted.
std::map<int64_t, int> Count(const RunLog& r, size_t first, size_t last) {
  std::map<int64_t, int> count;
  for (size_t k = first; k < last && k < r.steps.size(); ++k)
    for (int64_t i : r.steps[k]) ++count[i];
  return count;
}

void ExpectOneEpochExactly(const std::map<int64_t, int>& count) {
  EXPECT_EQ(static_cast<int64_t>(count.size()), kWindows) << "windows of the interrupted epoch";
  for (const auto& [i, n] : count) EXPECT_EQ(n, 1) << "window " << i << " trained " << n << " times in one epoch";
}

// Largest |a - b| over every parameter and floating buffer of two checkpoints (and how many compared).
std::pair<double, int64_t> MaxWeightDifference(const fs::path& a, const fs::path& b) {
  auto ma = model::LoadModel(a.string());
  auto mb = model::LoadModel(b.string());
  double worst = 0;
  int64_t compared = 0;
  for (const auto& [x, y] : std::vector<std::pair<torch::nn::Module*, torch::nn::Module*>>{
           {ma.depth.get(), mb.depth.get()}, {ma.pose.get(), mb.pose.get()}}) {
    auto px = x->named_parameters(true), py = y->named_parameters(true);
    for (const auto& item : px) {
      worst = std::max(worst, (item.value() - py[item.key()]).abs().max().item<double>());
      ++compared;
    }
    auto bx = x->named_buffers(true), by = y->named_buffers(true);
    for (const auto& item : bx) {
      if (!item.value().is_floating_point()) {
        EXPECT_TRUE(torch::equal(item.value(), by[item.key()])) << item.key();
        continue;
      }
      worst = std::max(worst, (item.value() - by[item.key()]).abs().max().item<double>());
      ++compared;
    }
  }
  return {worst, compared};
}

json State(const fs::path& out) {
  std::ifstream in(fs::path(train::ResolveCheckpoint(out.string())) / "trainer_state.json");
  return json::parse(in);
}

// Same global batch, other world size: the data and (to float tolerance) the weights of an uninterrupted
// run. 1e-4 bounds the weights' drift over 26 Adam steps at lr 1e-3 from reordered float sums. Measured
// here: 0 (two partial sums give the same float in either order; with more ranks or micro-batches the
// order of the sums changes the last bits). Mutation check: micro-batches that do not restart from the
// step's BN statistics move the weights by 0.25.
void CheckElastic(ElasticTest* t, const fs::path& ref, const fs::path& out, int ranks_after, int64_t accumulate_after) {
  const RunLog a = ReadRun(ref), b = ReadRun(out);
  ASSERT_EQ(static_cast<int64_t>(a.steps.size()), kSteps);
  ASSERT_EQ(static_cast<int64_t>(b.steps.size()), kSteps) << "steps before + after the resume";
  for (int64_t k = 0; k < kSteps; ++k) EXPECT_EQ(a.steps[k], b.steps[k]) << "global step " << k + 1;
  ExpectOneEpochExactly(Count(b, 0, kWindows / 2));
  // The resume is on record, with what changed.
  const auto elastic = std::find_if(b.events.begin(), b.events.end(),
                                    [](const json& e) { return e.at("event") == "elastic_resume"; });
  ASSERT_NE(elastic, b.events.end()) << "no elastic_resume event in " << out / "metrics.jsonl";
  EXPECT_EQ((*elastic)["to"]["world"], ranks_after);
  EXPECT_EQ((*elastic)["to"]["accumulate"], accumulate_after);
  EXPECT_EQ((*elastic)["to"]["global_batch"], 2);
  EXPECT_EQ((*elastic)["from"]["global_batch"], 2);
  EXPECT_EQ((*elastic)["lr_factor"], 1.0);
  EXPECT_EQ((*elastic)["epoch_position"], 2 * kStopAt);
  const json s = State(out);
  EXPECT_EQ(s["world"], ranks_after);
  EXPECT_EQ(s["accumulate"], accumulate_after);
  EXPECT_EQ(s["global_batch"], 2);
  EXPECT_EQ(s["global_step"], kSteps);
  EXPECT_EQ(s["epoch"], 1);
  EXPECT_EQ(s["epoch_position"], 2 * (kSteps - kWindows / 2));
  const auto [worst, compared] = MaxWeightDifference(train::ResolveCheckpoint(ref.string()),
                                                     train::ResolveCheckpoint(out.string()));
  EXPECT_GT(compared, 20);
  EXPECT_LT(worst, 1e-4) << "final weights differ from the uninterrupted run's by " << worst;
  ::testing::Test::RecordProperty("max_weight_difference", std::to_string(worst));
  std::printf("elastic resume to %d rank(s) x accumulate %ld: max |weight difference| to the uninterrupted run %.3g\n",
              ranks_after, static_cast<long>(accumulate_after), worst);
  // `rdvo inspect` shows the world size, the global batch and the position in the epoch.
  const auto inspect = RunCommand(RdvoBin() + " inspect " + Q(out));
  ASSERT_EQ(inspect.exit_code, 0) << inspect.output;
  std::ostringstream world;
  world << "world size " << ranks_after << "  global batch 2 (world " << ranks_after << " x batch 1 x accumulate "
        << accumulate_after << ")";
  EXPECT_NE(inspect.output.find(world.str()), std::string::npos) << inspect.output;
  EXPECT_NE(inspect.output.find("position in epoch 1: 8 of 44 windows done"), std::string::npos) << inspect.output;
  (void)t;
}

TEST_F(ElasticTest, TwoRanksResumedOnOneRankKeepTheGlobalBatchByAccumulation) {
  const fs::path ref = tmp_ / "ref", out = tmp_ / "two-then-one";
  auto r = Train(2, ref, kSteps);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = Train(2, out, kStopAt);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = Train(1, out, kSteps, "--resume " + Q(out));  // --accumulate 0 (auto) becomes 2
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("elastic resume: global batch 2 (world 2 x batch 1 x accumulate 1) -> 2 (world 1 x "
                          "batch 1 x accumulate 2)"),
            std::string::npos)
      << r.output;
  CheckElastic(this, ref, out, 1, 2);
}

TEST_F(ElasticTest, OneRankAccumulatingResumedOnTwoRanks) {
  const fs::path ref = tmp_ / "ref", out = tmp_ / "one-then-two";
  auto r = Train(2, ref, kSteps);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = Train(1, out, kStopAt, "--accumulate 2");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = Train(2, out, kSteps, "--resume " + Q(out));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  CheckElastic(this, ref, out, 2, 1);
}

TEST_F(ElasticTest, AnotherGlobalBatchIsRefusedOrTakenWithAStatedLearningRateRule) {
  const fs::path out = tmp_ / "change";
  auto r = Train(2, out, kStopAt);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::string latest = train::ResolveCheckpoint(out.string());
  // 1 rank x batch 1 x accumulate 1 = 1 window per step, the checkpoint's 2: refused, nothing trained.
  r = Train(1, out, kSteps, "--accumulate 1 --resume " + Q(out));
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("the checkpoint's global batch is 2 (world 2 x batch 1 x accumulate 1) but this run's "
                          "would be 1 (world 1 x batch 1 x accumulate 1)"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("--global-batch-change"), std::string::npos) << r.output;
  EXPECT_EQ(train::ResolveCheckpoint(out.string()), latest) << "a refused resume must not train";
  // With the linear rule: lr x 1/2, logged; the epoch still reads each window once (in steps of 1 now).
  const int64_t more = 10;
  r = Train(1, out, kStopAt + more, "--accumulate 1 --global-batch-change linear --resume " + Q(out));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const RunLog run = ReadRun(out);
  ASSERT_EQ(static_cast<int64_t>(run.steps.size()), kStopAt + more);
  for (int64_t k = 0; k < kStopAt; ++k) EXPECT_EQ(run.steps[k].size(), 2u);
  for (int64_t k = kStopAt; k < kStopAt + more; ++k) EXPECT_EQ(run.steps[k].size(), 1u);
  std::map<int64_t, int> seen = Count(run, 0, run.steps.size());
  EXPECT_EQ(static_cast<int64_t>(seen.size()), 2 * kStopAt + more);  // no window twice so far
  for (const auto& [i, n] : seen) EXPECT_EQ(n, 1) << i;
  for (int64_t k = 0; k < kStopAt; ++k) EXPECT_DOUBLE_EQ(run.lr[k], 1e-3);
  for (int64_t k = kStopAt; k < kStopAt + more; ++k) EXPECT_DOUBLE_EQ(run.lr[k], 0.5e-3);
  const auto e = std::find_if(run.events.begin(), run.events.end(),
                              [](const json& x) { return x.at("event") == "elastic_resume"; });
  ASSERT_NE(e, run.events.end());
  EXPECT_EQ((*e)["rule"], "linear");
  EXPECT_DOUBLE_EQ((*e)["lr_factor"].get<double>(), 0.5);
  // The factor stays with the run: a further resume at the same global batch keeps lr x 1/2.
  EXPECT_DOUBLE_EQ(State(out)["lr_scale"].get<double>(), 0.5);
  r = Train(1, out, kStopAt + more + 2, "--resume " + Q(out));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const RunLog again = ReadRun(out);
  ASSERT_EQ(static_cast<int64_t>(again.lr.size()), kStopAt + more + 2);
  EXPECT_DOUBLE_EQ(again.lr.back(), 0.5e-3);
}

}  // namespace
}  // namespace rdvo
