// TensorBoard events of a real training run, read back by an independent reader: `rdvo train` under
// mpirun -np 2 (tiny config, synthetic shards, validation every 3 steps, a depth preview every 2),
// then tensorboard/tb_reader.py (python3-protobuf with its own run-time descriptors, its own CRC-32C)
// reads the event file; every scalar must equal metrics.jsonl's value at its step as a float32, and
// nothing else may be there. Corrupted copies (length CRC, payload, cut short) are refused by the
// reader, so its checks are real. --notensorboard writes no file; a resumed run writes a second file
// whose SessionLog START makes TensorBoard drop the steps the resume redoes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "tests/test_util.h"

namespace rdvo {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::RdvoBin;
using testing::RunCommand;

const char* kPython = "/usr/bin/python3";
const char* kMpiEnv = "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1 ";

std::string Q(const fs::path& p) { return "'" + p.string() + "'"; }

std::string Reader() { return std::string(kPython) + " " + Q(testing::SourceDir() / "tensorboard" / "tb_reader.py"); }

std::vector<fs::path> EventFiles(const fs::path& dir) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string().rfind("events.out.tfevents.", 0) == 0) out.push_back(e.path());
  std::sort(out.begin(), out.end());
  return out;
}

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

void WriteBytes(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary) << bytes;
}

// The tiny synthetic shards (testing::MakeTinySynthShards): 44 windows of 3 frames at 32x104.
class TensorBoardTest : public ::testing::Test {
 protected:
  void SetUp() override {
    RDVO_REQUIRE_PREREQUISITE(fs::exists(RdvoBin()), "the rdvo binary at " + RdvoBin());
    RDVO_REQUIRE_PREREQUISITE(RunCommand(std::string(kPython) + " -c 'import google.protobuf'").exit_code == 0,
                              "/usr/bin/python3 with python3-protobuf (the independent event-file reader)");
    const auto made = testing::MakeTinySynthShards(tmp_.path(), tmp_ / "shards");
    ASSERT_EQ(made.exit_code, 0) << made.output;
  }
  std::string Train(const fs::path& out, int64_t max_steps, const std::string& extra) const {
    return std::string(kMpiEnv) + "mpirun -np 2 --oversubscribe --bind-to none -x OMP_NUM_THREADS " + RdvoBin() +
           " train --data " + Q(tmp_ / "shards") + " --val-data " + Q(tmp_ / "shards") + " --out " + Q(out) +
           " --config tiny --threads 1 --epochs 100 --seed 5 --lr 1e-3 --ckpt-minutes 0 --log-every 0 --max-steps " +
           std::to_string(max_steps) + " " + extra;
  }
  json Read(const fs::path& file) const {
    const auto r = RunCommand(Reader() + " " + Q(file) + " 2>" + Q(tmp_ / "reader.err"));
    EXPECT_EQ(r.exit_code, 0) << ReadBytes(tmp_ / "reader.err");
    return r.exit_code == 0 ? json::parse(r.output) : json();
  }
  testing::TempDir tmp_{"rdvo-tensorboard"};
};

TEST_F(TensorBoardTest, EveryScalarOfMetricsJsonlReadsBackThroughAnIndependentReader) {
  const fs::path run = tmp_ / "run";
  const auto t = RunCommand(Train(run, 6, "--val-every 3 --tb-image-every 2"));
  ASSERT_EQ(t.exit_code, 0) << t.output;
  const auto files = EventFiles(run);
  ASSERT_EQ(files.size(), 1u);
  EXPECT_TRUE(std::regex_match(files[0].filename().string(), std::regex(R"(events\.out\.tfevents\.\d{10}\..+)")))
      << files[0];
  const json tb = Read(files[0]);
  ASSERT_FALSE(tb.is_null());
  EXPECT_EQ(tb["file_version"], "brain.Event:2");
  EXPECT_EQ(tb["session_starts"], json::array({1}));

  // (tag, step) -> value, each pair once.
  std::map<std::pair<std::string, int64_t>, double> scalars;
  for (const auto& s : tb["scalars"]) {
    const auto key = std::make_pair(s["tag"].get<std::string>(), s["step"].get<int64_t>());
    EXPECT_TRUE(scalars.emplace(key, s["value"].get<double>()).second) << key.first << " twice at " << key.second;
  }
  // Every scalar of metrics.jsonl, as the float32 TensorBoard stores.
  size_t expected = 0, step_lines = 0, val_lines = 0;
  auto expect = [&](const std::string& tag, int64_t step, double value) {
    ++expected;
    const auto it = scalars.find({tag, step});
    ASSERT_NE(it, scalars.end()) << tag << " missing at step " << step;
    EXPECT_EQ(static_cast<float>(it->second), static_cast<float>(value)) << tag << " at step " << step;
  };
  std::set<std::string> loss_terms;
  for (const json& line : testing::JsonLines(run / "metrics.jsonl")) {
    if (line.contains("event")) continue;
    const int64_t step = line.at("step").get<int64_t>();
    if (line.contains("val")) {
      ++val_lines;
      for (const auto& [k, v] : line["val"].items()) expect("val/" + k, step, v.get<double>());
      continue;
    }
    ++step_lines;
    for (const auto& [k, v] : line.at("loss").items()) {
      expect("loss/" + k, step, v.get<double>());
      loss_terms.insert(k);
    }
    for (const char* key : {"lr", "step_time", "allreduce_time", "frames_per_s", "epoch", "skipped_steps"})
      expect(std::string("train/") + key, step, line.at(key).get<double>());
    expect("train/allreduce_share", step, line["allreduce_time"].get<double>() / line["step_time"].get<double>());
  }
  EXPECT_EQ(step_lines, 6u);
  EXPECT_EQ(val_lines, 2u);
  EXPECT_GE(loss_terms.size(), 5u);  // total, reprojection, photometric, mask_reg, fb_consistency, smoothness
  EXPECT_EQ(scalars.size(), expected);  // nothing in the events that metrics.jsonl does not have

  // Depth previews at steps 2, 4, 6: PNGs of the network's resolution.
  std::vector<int64_t> image_steps;
  for (const auto& im : tb["images"]) {
    image_steps.push_back(im["step"].get<int64_t>());
    EXPECT_EQ(im["tag"], "depth/preview");
    EXPECT_EQ(im["colorspace"], 3);
    EXPECT_EQ(im["height"], 32);
    EXPECT_EQ(im["width"], 104);
    EXPECT_EQ(im["png_height"], 32);
    EXPECT_EQ(im["png_width"], 104);
  }
  EXPECT_EQ(image_steps, (std::vector<int64_t>{2, 4, 6}));

  // The reader checks what it reads: a flipped bit in a length CRC, in a payload, or a cut-short file.
  const std::string bytes = ReadBytes(files[0]);
  uint64_t first_len = 0;
  for (int i = 7; i >= 0; --i) first_len = (first_len << 8) | static_cast<unsigned char>(bytes[i]);
  const size_t second = 16 + first_len;  // the second record's offset
  struct Corruption {
    std::string name, bytes, message;
  };
  std::string bad_length_crc = bytes, bad_payload = bytes;
  bad_length_crc[second + 9] ^= 0x01;
  bad_payload[second + 14] ^= 0x40;
  for (const Corruption& c : {Corruption{"length-crc", bad_length_crc, "record 1 at byte " + std::to_string(second) +
                                                                           ": length CRC mismatch"},
                              Corruption{"payload", bad_payload, "record 1 at byte " + std::to_string(second) +
                                                                     ": payload CRC mismatch"},
                              Corruption{"cut", bytes.substr(0, bytes.size() - 3), ": cut short"}}) {
    const fs::path bad = tmp_ / ("bad-" + c.name);
    WriteBytes(bad, c.bytes);
    const auto r = RunCommand(Reader() + " " + Q(bad));
    EXPECT_EQ(r.exit_code, 1) << c.name << ": " << r.output;
    EXPECT_NE(r.output.find(c.message), std::string::npos) << c.name << ": " << r.output;
  }

  // A resume writes a file of its own, starting a session at its first step.
  const auto resumed = RunCommand(Train(run, 8, "--resume " + Q(run) + " --tb-image-every 0"));
  ASSERT_EQ(resumed.exit_code, 0) << resumed.output;
  const auto after = EventFiles(run);
  ASSERT_EQ(after.size(), 2u);
  const fs::path second_file = after[0] == files[0] ? after[1] : after[0];
  const json tb2 = Read(second_file);
  ASSERT_FALSE(tb2.is_null());
  EXPECT_EQ(tb2["session_starts"], json::array({7}));
  std::set<int64_t> steps;
  for (const auto& s : tb2["scalars"]) steps.insert(s["step"].get<int64_t>());
  EXPECT_EQ(steps, (std::set<int64_t>{7, 8}));
  EXPECT_TRUE(tb2["images"].empty());
}

TEST_F(TensorBoardTest, NoTensorboardWritesNoEventFile) {
  const fs::path run = tmp_ / "off";
  const auto t = RunCommand(Train(run, 1, "--notensorboard"));
  ASSERT_EQ(t.exit_code, 0) << t.output;
  EXPECT_TRUE(fs::exists(run / "metrics.jsonl"));
  EXPECT_TRUE(EventFiles(run).empty());
}

}  // namespace
}  // namespace rdvo
