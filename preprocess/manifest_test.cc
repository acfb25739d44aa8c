// MergeManifests / MergeTaskManifests on hand-written task manifests: the merged manifest entry by entry
// (sorted by file name, every field kept, totals summed, task 0 of 1) and every refusal (no input, another
// config, another folder, a shard listed twice, a missing task, mixed splits, nothing to merge).
#include "preprocess/manifest.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <tuple>

#include "preprocess/preprocess.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;
using rdvo::testing::ExpectError;
using rdvo::testing::TempDir;

// One shard entry as a manifest stores it: drives (name, frames, windows), totals, checksum, bytes.
json Shard(const std::string& path, const std::vector<std::tuple<std::string, int, int>>& drives, const std::string& crc,
           int64_t bytes) {
  json d = json::array();
  int frames = 0, windows = 0;
  for (const auto& [name, f, w] : drives) {
    d.push_back({{"name", name}, {"frames", f}, {"windows", w}});
    frames += f;
    windows += w;
  }
  return {{"path", path}, {"drives", d}, {"frames", frames}, {"windows", windows}, {"checksum", crc}, {"bytes", bytes}};
}

json TaskManifest(int index, int count, const json& shards, const json& config = json{{"seq_len", 3}, {"height", 32}}) {
  return {{"format", "rdvo-manifest"}, {"format_version", kManifestFormatVersion},
          {"shard_format_version", kShardFormatVersion}, {"rdvo_version", "0.1.0"},
          {"config", config}, {"task_index", index}, {"task_count", count}, {"shards", shards}};
}

void Write(const fs::path& path, const json& j) { std::ofstream(path) << j.dump(2); }

struct ExpectedShard {
  std::string file;
  std::vector<std::string> drives;
  std::vector<int64_t> drive_frames, drive_windows;
  int64_t frames, windows;
  std::string checksum;
  int64_t bytes;
};

void ExpectShards(const Manifest& m, const fs::path& root, const std::vector<ExpectedShard>& expected) {
  ASSERT_EQ(m.shards.size(), expected.size());
  for (size_t i = 0; i < expected.size(); ++i) {
    const ManifestShard& s = m.shards[i];
    const ExpectedShard& e = expected[i];
    EXPECT_EQ(s.path, (root / e.file).string()) << i;
    EXPECT_EQ(s.drives, e.drives) << i;
    EXPECT_EQ(s.drive_frames, e.drive_frames) << i;
    EXPECT_EQ(s.drive_windows, e.drive_windows) << i;
    EXPECT_EQ(s.frames, e.frames) << i;
    EXPECT_EQ(s.windows, e.windows) << i;
    EXPECT_EQ(s.checksum, e.checksum) << i;
    EXPECT_EQ(s.bytes, e.bytes) << i;
  }
}

class MergeTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::canonical(tmp_.path());
    // Task 0 of 3 wrote shards 2 and 0 (in that order), task 1 shard 1, task 2 none (all its drives too short).
    Write(root_ / "manifest.task-0-of-3.json",
          TaskManifest(0, 3, json::array({Shard("shard_00002.h5", {{"c", 12, 10}}, "crc32:0000000c", 3000),
                              Shard("shard_00000.h5", {{"a", 5, 3}, {"a2", 7, 5}}, "crc32:0000000a", 1000)})));
    Write(root_ / "manifest.task-1-of-3.json",
          TaskManifest(1, 3, json::array({Shard("shard_00001.h5", {{"b", 4, 2}}, "crc32:0000000b", 2000)})));
    Write(root_ / "manifest.task-2-of-3.json", TaskManifest(2, 3, json::array()));
  }
  std::vector<std::string> Tasks() const {
    return {(root_ / "manifest.task-0-of-3.json").string(), (root_ / "manifest.task-1-of-3.json").string(),
            (root_ / "manifest.task-2-of-3.json").string()};
  }
  const std::vector<ExpectedShard> expected_ = {
      {"shard_00000.h5", {"a", "a2"}, {5, 7}, {3, 5}, 12, 8, "crc32:0000000a", 1000},
      {"shard_00001.h5", {"b"}, {4}, {2}, 4, 2, "crc32:0000000b", 2000},
      {"shard_00002.h5", {"c"}, {12}, {10}, 12, 10, "crc32:0000000c", 3000}};
  TempDir tmp_{"rdvo-merge"};
  fs::path root_;
};

TEST_F(MergeTest, MergedManifestHoldsEveryShardSortedWithItsFields) {
  const Manifest m = MergeManifests(Tasks());
  EXPECT_EQ(m.root, root_.string());
  EXPECT_EQ(m.task_index, 0);
  EXPECT_EQ(m.task_count, 1);
  EXPECT_EQ(m.rdvo_version, "0.1.0");
  EXPECT_EQ(m.config, (json{{"seq_len", 3}, {"height", 32}}));
  EXPECT_EQ(m.shard_format_version, kShardFormatVersion);
  ExpectShards(m, root_, expected_);
  EXPECT_EQ(m.total_frames(), 12 + 4 + 12);
  EXPECT_EQ(m.total_windows(), 8 + 2 + 10);
  // The order of the inputs does not matter.
  std::vector<std::string> reversed = Tasks();
  std::reverse(reversed.begin(), reversed.end());
  ExpectShards(MergeManifests(reversed), root_, expected_);
}

TEST_F(MergeTest, MergeTaskManifestsWritesTheManifestAndReadsBackTheSame) {
  const Manifest merged = MergeTaskManifests(root_.string());
  ExpectShards(merged, root_, expected_);
  // manifest.json on disk: relative paths, totals, task 0 of 1, and ReadManifest gives back every entry.
  const json j = json::parse(std::ifstream(root_ / "manifest.json"));
  EXPECT_EQ(j["total_frames"], 28);
  EXPECT_EQ(j["total_windows"], 20);
  EXPECT_EQ(j["task_index"], 0);
  EXPECT_EQ(j["task_count"], 1);
  ASSERT_EQ(j["shards"].size(), 3u);
  EXPECT_EQ(j["shards"][0]["path"], "shard_00000.h5");
  EXPECT_EQ(j["shards"][0]["drives"][1], (json{{"name", "a2"}, {"frames", 7}, {"windows", 5}}));
  ExpectShards(ReadManifest(root_.string()), root_, expected_);
}

TEST_F(MergeTest, RefusesWhatCannotBeMerged) {
  ExpectError([] { MergeManifests({}); }, "no manifests given");
  // Another preprocessing config.
  Write(root_ / "other.json", TaskManifest(1, 3, json::array({Shard("shard_00001.h5", {{"b", 4, 2}}, "crc32:0000000b", 2000)}),
                                           {{"seq_len", 5}, {"height", 32}}));
  ExpectError([&] { MergeManifests({Tasks()[0], (root_ / "other.json").string()}); },
              (root_ / "other.json").string() + ": preprocessing config differs");
  // A manifest of another folder.
  TempDir elsewhere("rdvo-merge-elsewhere");
  Write(elsewhere / "m.json", TaskManifest(1, 3, json::array()));
  ExpectError([&] { MergeManifests({Tasks()[0], (elsewhere / "m.json").string()}); }, "must be in the same folder");
  // A shard listed by two tasks.
  Write(root_ / "dup.json", TaskManifest(1, 3, json::array({Shard("shard_00000.h5", {{"a", 5, 3}}, "crc32:0000000a", 1000)})));
  ExpectError([&] { MergeManifests({Tasks()[0], (root_ / "dup.json").string()}); },
              "shard " + (root_ / "shard_00000.h5").string() + " is listed by more than one manifest");
  // A shard path that leaves the folder is refused when the task manifest is read.
  Write(root_ / "escape.json", TaskManifest(1, 3, json::array({Shard("../x.h5", {{"x", 4, 2}}, "crc32:1", 1)})));
  ExpectError([&] { MergeManifests({(root_ / "escape.json").string()}); }, "leaves the manifest's folder");
  fs::remove(root_ / "other.json");
  fs::remove(root_ / "dup.json");
  fs::remove(root_ / "escape.json");

  // MergeTaskManifests: a task not finished, mixed splits, nothing to merge, no folder.
  fs::rename(root_ / "manifest.task-1-of-3.json", root_ / "moved.json");
  ExpectError([&] { MergeTaskManifests(root_.string()); }, "manifest.task-1-of-3.json is missing (task 1 not finished?)");
  Write(root_ / "manifest.task-1-of-2.json", TaskManifest(1, 2, json::array()));
  ExpectError([&] { MergeTaskManifests(root_.string()); }, "task manifests of different splits");
  EXPECT_FALSE(fs::exists(root_ / "manifest.json"));  // nothing written by a refused merge
  TempDir none("rdvo-merge-none");
  ExpectError([&] { MergeTaskManifests(none.path().string()); }, "no manifest.task-I-of-N.json files to merge");
  ExpectError([&] { MergeTaskManifests((none / "missing").string()); }, "not a folder");
}

}  // namespace
}  // namespace rdvo::preprocess
