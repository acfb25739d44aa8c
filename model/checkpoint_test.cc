#include "model/checkpoint.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>

#include "model/sequence.h"
#include "tests/test_util.h"

namespace rdvo::model {
namespace {

class CheckpointTest : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(0);
  }
};

TEST_F(CheckpointTest, SaveLoadRoundTripGivesIdenticalOutputs) {
  rdvo::testing::TempDir tmp("rdvo-ckpt");
  ModelConfig c = ModelConfig::Preset("paper");  // BatchNorm: buffers must round-trip too
  c.width_mult = 0.125;
  c.height = 32;
  c.width = 104;
  DepthNet depth(c);
  PoseNet pose(c);
  // One train-mode pass so the BatchNorm running statistics differ from their initial values.
  RunForwardBackward(depth, pose, torch::rand({1, 2, 3, 32, 104}));
  depth->eval();
  pose->eval();
  const std::string dir = (tmp / "ckpt").string();
  SaveModel(dir, c, depth, pose);
  EXPECT_TRUE(std::filesystem::exists(tmp / "ckpt" / "model.pt"));
  EXPECT_TRUE(std::filesystem::exists(tmp / "ckpt" / "config.json"));

  LoadedModel m = LoadModel(dir);
  EXPECT_TRUE(m.config == c);
  torch::NoGradGuard no_grad;
  const auto images = torch::rand({1, 3, 3, 32, 104});
  const auto a = RunSequence(depth, pose, images);
  const auto b = RunSequence(m.depth, m.pose, images);
  EXPECT_TRUE(torch::equal(a.inv_depth, b.inv_depth));
  EXPECT_TRUE(torch::equal(a.pose_vec, b.pose_vec));
  // A freshly initialised net gives different outputs (the load really replaced the weights).
  DepthNet fresh(c);
  fresh->eval();
  EXPECT_GT((fresh->forward(images.select(1, 0)).first - a.inv_depth.select(1, 0)).abs().max().item<double>(), 1e-4);
  // Running BatchNorm statistics were restored.
  const auto& rm = m.depth->named_buffers()["enc0.norm.running_mean"];
  EXPECT_TRUE(torch::equal(rm, depth->named_buffers()["enc0.norm.running_mean"]));
  EXPECT_GT(rm.abs().sum().item<double>(), 0.0);
}

TEST_F(CheckpointTest, PreservesOtherKeysAndReportsErrors) {
  rdvo::testing::TempDir tmp("rdvo-ckpt");
  const ModelConfig c = ModelConfig::Preset("tiny");
  DepthNet depth(c);
  PoseNet pose(c);
  const std::string dir = (tmp / "ckpt").string();
  std::filesystem::create_directories(dir);
  {
    std::ofstream out(dir + "/config.json");
    out << R"({"train": {"lr": 0.0002}})";
  }
  SaveModel(dir, c, depth, pose);
  nlohmann::json j;
  std::ifstream(dir + "/config.json") >> j;
  EXPECT_DOUBLE_EQ(j["train"]["lr"].get<double>(), 0.0002);
  EXPECT_EQ(j["model"]["name"], "tiny");
  for (const auto& e : std::filesystem::directory_iterator(dir))
    EXPECT_EQ(e.path().string().find(".tmp."), std::string::npos) << "leftover temp file " << e.path();

  // Config/weights mismatch: a wider config.json than model.pt holds.
  j["model"]["width_mult"] = 0.5;
  {
    std::ofstream out(dir + "/config.json");
    out << j.dump();
  }
  try {
    LoadModel(dir);
    FAIL() << "expected a shape error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("model.pt"), std::string::npos) << e.what();
  }
  EXPECT_THROW(LoadModel((tmp / "missing").string()), std::runtime_error);

  ModelConfig other = c;
  other.norm = NormType::kBatch;
  try {
    CheckConfigMatches(c, other, "resume");
    FAIL() << "expected a mismatch";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("norm"), std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(CheckConfigMatches(c, c, "same"));
}

}  // namespace
}  // namespace rdvo::model
