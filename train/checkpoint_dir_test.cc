// The on-disk checkpoint protocol (train/checkpoint_dir.h) on hand-made directories: names, resolution,
// commit, and retention (PruneCheckpoints), independent of what a checkpoint holds.
#include "train/checkpoint_dir.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "tests/test_util.h"

namespace rdvo::train {
namespace {

namespace fs = std::filesystem;

void Touch(const fs::path& p, const std::string& text = "{}") {
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
}

// A complete checkpoint dir of `step` (what the protocol looks at: trainer_state.json).
void MakeCheckpoint(const fs::path& out, int64_t step) {
  Touch(out / CheckpointName(step) / "weights.pt", "w");
  Touch(out / CheckpointName(step) / "trainer_state.json");
}

void SetLatest(const fs::path& out, int64_t step) { Touch(out / "latest", CheckpointName(step) + "\n"); }

std::vector<std::string> Names(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(dir)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(CheckpointDir, NamesAndResolution) {
  EXPECT_EQ(CheckpointName(42), "ckpt-00000042");
  EXPECT_EQ(CheckpointName(123456789), "ckpt-123456789");
  rdvo::testing::TempDir tmp("rdvo-ckptdir");
  const fs::path out = tmp.path();
  EXPECT_THROW(ResolveCheckpoint(out.string()), std::runtime_error);
  MakeCheckpoint(out, 2);
  MakeCheckpoint(out, 4);
  SetLatest(out, 2);
  EXPECT_EQ(ResolveCheckpoint(out.string()), (out / "ckpt-00000002").string());  // `latest`, not the newest
  EXPECT_EQ(ResolveCheckpoint((out / "ckpt-00000004").string()), (out / "ckpt-00000004").string());
  SetLatest(out, 6);  // names a dir that does not exist: the newest complete one instead
  EXPECT_EQ(ResolveCheckpoint(out.string()), (out / "ckpt-00000004").string());
}

TEST(CheckpointDir, CommitWritesUnderTheFinalNameAndUpdatesLatest) {
  rdvo::testing::TempDir tmp("rdvo-ckptdir");
  const fs::path out = tmp.path();
  for (const auto order : {CheckpointOrder::kDurableFirst, CheckpointOrder::kVisibleFirst}) {
    const std::string dir = CommitCheckpoint(out.string(), 7, order, [](const std::string& d, files::Durability) {
      Touch(fs::path(d) / "trainer_state.json", "{\"global_step\": 7}");
    });
    EXPECT_EQ(dir, (out / "ckpt-00000007").string());
    EXPECT_EQ(ResolveCheckpoint(out.string()), dir);
  }
  EXPECT_EQ(Names(out), (std::vector<std::string>{"ckpt-00000007", "latest"}));  // no temp, no .old left
  // A failing writer leaves the previous checkpoint, `latest` and nothing else.
  EXPECT_THROW(CommitCheckpoint(out.string(), 8, CheckpointOrder::kDurableFirst,
                                [](const std::string&, files::Durability) { throw std::runtime_error("disk"); }),
               std::runtime_error);
  EXPECT_EQ(Names(out), (std::vector<std::string>{"ckpt-00000007", "latest"}));
}

TEST(CheckpointDir, PruneKeepsTheNewestAndWhatLatestNames) {
  rdvo::testing::TempDir tmp("rdvo-ckptdir");
  const fs::path out = tmp.path();
  for (int64_t step : {10, 20, 30, 40, 50}) MakeCheckpoint(out, step);
  Touch(out / "ckpt-00000005" / "weights.pt");          // incomplete (no trainer_state.json): not counted
  Touch(out / ".ckpt-00000060.tmp" / "weights.pt");     // being written: never touched
  Touch(out / "notes.txt", "user file");
  SetLatest(out, 50);
  EXPECT_EQ(PruneCheckpoints(out.string(), 3), (std::vector<std::string>{"ckpt-00000010", "ckpt-00000020"}));
  EXPECT_EQ(Names(out), (std::vector<std::string>{".ckpt-00000060.tmp", "ckpt-00000005", "ckpt-00000030",
                                                  "ckpt-00000040", "ckpt-00000050", "latest", "notes.txt"}));
  EXPECT_TRUE(PruneCheckpoints(out.string(), 3).empty());  // idempotent
  // `latest` names an older checkpoint (a user pointed it back): that one stays, the oldest others go.
  SetLatest(out, 30);
  EXPECT_EQ(PruneCheckpoints(out.string(), 1), (std::vector<std::string>{"ckpt-00000040", "ckpt-00000050"}));
  EXPECT_TRUE(fs::exists(out / "ckpt-00000030" / "trainer_state.json"));
  EXPECT_EQ(ResolveCheckpoint(out.string()), (out / "ckpt-00000030").string());
  EXPECT_THROW(PruneCheckpoints(out.string(), 0), std::invalid_argument);
}

TEST(CheckpointDir, StaleTempsAndHalfDeletedDirsAreRemoved) {
  rdvo::testing::TempDir tmp("rdvo-ckptdir");
  const fs::path out = tmp.path();
  MakeCheckpoint(out, 3);
  Touch(out / ".ckpt-00000004.tmp" / "weights.pt");  // a kill inside CommitCheckpoint
  Touch(out / ".ckpt-00000001.del" / "weights.pt");  // a kill inside PruneCheckpoints
  Touch(out / ".ckpt-00000003.old" / "trainer_state.json");  // may be the only copy: kept
  RemoveStaleCheckpointTemps(out.string());
  EXPECT_EQ(Names(out), (std::vector<std::string>{".ckpt-00000003.old", "ckpt-00000003"}));
}

}  // namespace
}  // namespace rdvo::train
