// The tiny config must memorise a fixed 3-frame synthetic sequence: inverse depth of a textured plane
// and known small relative poses. Proves that gradients reach both nets and flow through the state.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"
#include "model/sequence.h"

namespace rdvo::model {
namespace {

TEST(OverfitTest, TinyFitsThreeFrameSequence) {
  torch::set_num_threads(1);
  torch::manual_seed(0);
  const ModelConfig c = ModelConfig::Preset("tiny");
  const int64_t H = c.height, W = c.width, T = 3;
  // A smooth random texture seen through a window that slides 4 px per frame.
  const auto texture = torch::nn::functional::interpolate(
                           torch::rand({1, 3, H / 4, (W + 4 * T) / 4}),
                           torch::nn::functional::InterpolateFuncOptions()
                               .size(std::vector<int64_t>{H, W + 4 * T})
                               .mode(torch::kBilinear)
                               .align_corners(false))
                           .squeeze(0);
  std::vector<torch::Tensor> frames, inv_depth_gt;
  const auto rows = torch::linspace(0, 1, H).view({1, H, 1}).expand({1, H, W});
  for (int64_t t = 0; t < T; ++t) {
    frames.push_back(texture.narrow(2, 4 * t, W));
    inv_depth_gt.push_back(0.2 + 0.3 * rows + 0.05 * t);  // ground plane, getting closer
  }
  const auto images = torch::stack(frames, 0).unsqueeze(0);            // [1,T,3,H,W]
  const auto xi_gt = torch::stack(inv_depth_gt, 0).unsqueeze(0);        // [1,T,1,H,W]
  const auto pose_gt = torch::tensor({{0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
                                      {0.01, -0.005, 0.04, 0.002, -0.004, 0.001},
                                      {0.015, 0.0, 0.03, -0.003, 0.005, 0.0}})
                           .unsqueeze(0);                                // [1,T,6]

  DepthNet depth(c);
  PoseNet pose(c);
  std::vector<torch::Tensor> params = depth->parameters();
  for (const auto& p : pose->parameters()) params.push_back(p);
  torch::optim::Adam adam(params, torch::optim::AdamOptions(3e-3));

  double depth0 = 0, pose0 = 0, depth_l1 = 0, pose_l1 = 0;
  int steps = 0;
  bool state_grad_seen = false;
  for (; steps < 300; ++steps) {
    adam.zero_grad();
    const SequenceOutput out = RunSequence(depth, pose, images);
    const auto l_depth = (out.inv_depth - xi_gt).abs().mean();
    const auto l_pose = (out.pose_vec - pose_gt).narrow(1, 1, T - 1).abs().mean();
    depth_l1 = l_depth.item<double>();
    pose_l1 = l_pose.item<double>();
    if (steps == 0) {
      depth0 = depth_l1;
      pose0 = pose_l1;
    }
    if (depth_l1 < 0.1 * depth0 && pose_l1 < 0.1 * pose0) break;  // both dropped by >= 90 %
    (l_depth / depth0 + l_pose / pose0).backward();
    if (steps == 0) {
      // The hidden-state half of the first pose ConvLSTM's weights only gets gradient through h_{t-1}.
      const torch::Tensor w = pose->named_parameters()["enc0_lstm.conv.weight"];  // a copy: the dict is a temporary
      const int64_t in = w.size(1) - w.size(0) / 4;
      state_grad_seen = w.grad().narrow(1, in, w.size(0) / 4).abs().sum().item<double>() > 0.0;
    }
    adam.step();
  }
  std::printf("steps %d: depth L1 %.4f -> %.4f, pose L1 %.5f -> %.5f\n", steps, depth0, depth_l1, pose0, pose_l1);
  EXPECT_TRUE(state_grad_seen);
  EXPECT_LT(depth_l1, 0.1 * depth0);
  EXPECT_LT(pose_l1, 0.1 * pose0);
}

}  // namespace
}  // namespace rdvo::model
