// NaN injected into ONE rank (test hook RDVO_TEST_NAN_AT_STEP + RDVO_TEST_HOOK_RANK, common/fault_hooks.h)
// under mpirun -np 2: the step is skipped on every rank (no weight, Adam-moment or batch-norm-statistic
// change: the state after the poisoned step equals the state before it, bit for bit), it is counted in
// metrics.jsonl and trainer_state.json, and later steps train on with finite weights identical on both
// ranks. Both a NaN loss and a NaN input pixel (which also reaches the BN running statistics), with
// GroupNorm (tiny) and BatchNorm.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "model/config.h"
#include "tests/test_util.h"
#include "train/comm.h"
#include "train/test_scene.h"
#include "train/trainer.h"

namespace rdvo::train {
namespace {

namespace fs = std::filesystem;

struct NanSetup {
  model::ModelConfig cfg;
  std::shared_ptr<VectorWindowSource> data;
};

NanSetup Make(const std::string& norm) {
  NanSetup s;
  s.cfg = model::ModelConfig::Preset("tiny");
  s.cfg.norm = model::ParseNormType(norm);
  testing::SceneOptions so;
  so.frames = 2;
  if (s.cfg.norm == model::NormType::kBatch) {
    s.cfg.height = 64;  // training BatchNorm needs more than one value per channel at the deepest level
    s.cfg.width = 208;
  }
  so.height = s.cfg.height;
  so.width = s.cfg.width;
  s.data = std::make_shared<VectorWindowSource>(testing::SceneWindows(so, 8, 41));
  return s;
}

TrainOptions Options(int64_t steps) {
  TrainOptions o = TrainOptions::Preset("paper");
  o.max_steps = steps;
  o.quiet = true;
  o.lr = 1e-3;
  o.seed = 7;
  return o;
}

// State of both nets + the step count; identical on every rank is checked against rank 0's copy.
torch::Tensor RunSteps(const NanSetup& s, int64_t steps, const std::string& out, const Communicator& comm) {
  Trainer t(Options(steps), s.cfg, s.data, nullptr, comm, out);
  const auto summary = t.Run();
  EXPECT_EQ(summary.steps, steps);
  // Parameters and floating-point buffers (BN running mean/var). BN's integer num_batches_tracked
  // counts forward passes, skipped ones included; it is unused with a fixed momentum.
  std::vector<torch::Tensor> parts;
  for (torch::nn::Module* m : {static_cast<torch::nn::Module*>(t.depth().get()),
                               static_cast<torch::nn::Module*>(t.pose().get())}) {
    for (const auto& p : m->named_parameters(true)) parts.push_back(p.value().detach().reshape({-1}).to(torch::kDouble));
    for (const auto& b : m->named_buffers(true))
      if (b.value().is_floating_point()) parts.push_back(b.value().detach().reshape({-1}).to(torch::kDouble));
  }
  return torch::cat(parts).contiguous();
}

bool SameOnAllRanks(const torch::Tensor& mine, const Communicator& comm) {
  auto root = mine.clone();
  comm.Broadcast(root, 0);
  return comm.AnyRank(!torch::equal(mine, root)) == false;
}

std::string SharedTempDir(const Communicator& comm, const std::string& tag) {
  std::string dir;
  if (comm.is_root()) {
    std::string tmpl = (fs::temp_directory_path() / (tag + "-XXXXXX")).string();
    dir = mkdtemp(tmpl.data());
  }
  comm.BroadcastString(dir);
  return dir;
}

TEST(FaultNan, OneRankNonFiniteSkipsTheStepEverywhere) {
  Communicator comm;
  ASSERT_EQ(comm.world(), 2);
  // A NaN pixel reaches BN's running statistics in the forward pass, so "batch / input" checks that a
  // skipped step also restores them; GroupNorm (tiny's default) has none.
  for (const auto& [norm, where] : std::vector<std::pair<std::string, std::string>>{
           {"group", "loss"}, {"group", "input"}, {"batch", "input"}}) {
    {
      SCOPED_TRACE(norm + " / NaN in the " + where);
      const NanSetup s = Make(norm);
      const std::string dir = SharedTempDir(comm, "rdvo-nan");
      unsetenv("RDVO_TEST_NAN_AT_STEP");
      const auto before = RunSteps(s, 2, dir + "/a", comm);  // state after steps 1-2, no fault
      setenv("RDVO_TEST_NAN_AT_STEP", "3", 1);
      setenv("RDVO_TEST_HOOK_RANK", "1", 1);
      setenv("RDVO_TEST_NAN_WHERE", where.c_str(), 1);
      const auto skipped = RunSteps(s, 3, dir + "/b", comm);  // same, plus the poisoned step 3
      const auto later = RunSteps(s, 5, dir + "/c", comm);    // and two normal steps after it
      unsetenv("RDVO_TEST_NAN_AT_STEP");
      unsetenv("RDVO_TEST_HOOK_RANK");
      unsetenv("RDVO_TEST_NAN_WHERE");
      // Step 3 changed nothing on either rank (rank 0 computed a finite gradient but did not step).
      EXPECT_TRUE(torch::equal(skipped, before))
          << "rank " << comm.rank() << ": the skipped step changed the state by "
          << (skipped - before).abs().max().item<double>();
      EXPECT_TRUE(torch::isfinite(later).all().item<bool>()) << "rank " << comm.rank();
      EXPECT_FALSE(torch::equal(later, before)) << "steps 4-5 must train";
      EXPECT_TRUE(SameOnAllRanks(skipped, comm));
      EXPECT_TRUE(SameOnAllRanks(later, comm));
      if (comm.is_root()) {
        // Counted: trainer_state.json and the step's metrics line.
        std::ifstream st(fs::path(dir) / "c" / "ckpt-00000005" / "trainer_state.json");
        const auto state = nlohmann::json::parse(st);
        EXPECT_EQ(state.at("skipped_steps").get<int64_t>(), 1);
        std::ifstream m(fs::path(dir) / "c" / "metrics.jsonl");
        std::string line;
        int lines = 0, skipped_lines = 0;
        while (std::getline(m, line)) {
          const auto j = nlohmann::json::parse(line);
          if (j.contains("event")) continue;  // the "finished" record
          ++lines;
          if (j.at("skipped").get<bool>()) {
            ++skipped_lines;
            EXPECT_EQ(j.at("step").get<int64_t>(), 3);
          }
          if (j.at("step").get<int64_t>() >= 3) {
            EXPECT_EQ(j.at("skipped_steps").get<int64_t>(), 1);
          }
        }
        EXPECT_EQ(lines, 5);
        EXPECT_EQ(skipped_lines, 1);
        fs::remove_all(dir);
      }
      comm.Barrier();
    }
  }
}

}  // namespace
}  // namespace rdvo::train
