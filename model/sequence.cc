#include "model/sequence.h"

#include <vector>

namespace rdvo::model {

SequenceOutput RunSequence(DepthNet& depth, PoseNet& pose, const torch::Tensor& images) {
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3 && images.size(0) >= 1 && images.size(1) >= 1,
              "RunSequence: expected images [B,T,3,H,W] with B, T >= 1, got ", images.sizes());
  const int64_t T = images.size(1);
  SequenceRunner runner(depth, pose);
  std::vector<torch::Tensor> inv_depth, pose_vec;
  inv_depth.reserve(T);
  pose_vec.reserve(T);
  for (int64_t t = 0; t < T; ++t) {
    auto out = runner.Step(images.select(1, t));
    inv_depth.push_back(std::move(out.inv_depth));
    pose_vec.push_back(std::move(out.pose_vec));
  }
  return {torch::stack(inv_depth, 1), torch::stack(pose_vec, 1)};
}

ForwardBackwardOutput RunForwardBackward(DepthNet& depth, PoseNet& pose, const torch::Tensor& images) {
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3, "RunForwardBackward: expected images [B,T,3,H,W], got ",
              images.sizes());
  const int64_t B = images.size(0);
  const SequenceOutput both = RunSequence(depth, pose, torch::cat({images, images.flip({1})}, 0));
  ForwardBackwardOutput out;
  out.forward = {both.inv_depth.narrow(0, 0, B), both.pose_vec.narrow(0, 0, B)};
  out.backward = {both.inv_depth.narrow(0, B, B), both.pose_vec.narrow(0, B, B)};
  return out;
}

SequenceRunner::StepOutput SequenceRunner::Step(const torch::Tensor& frame) {
  TORCH_CHECK(frame.dim() == 4 && frame.size(1) == 3, "SequenceRunner::Step: expected frame [B,3,H,W], got ",
              frame.sizes());
  if (!depth_state_.empty()) {
    const auto& h = depth_state_.levels[0].h;
    TORCH_CHECK(h.size(0) == frame.size(0), "SequenceRunner::Step: batch changed from ", h.size(0), " to ",
                frame.size(0), " without Reset()");
  }
  auto [inv_depth, depth_next] = depth_->forward(frame, depth_state_);
  auto [pose_vec, pose_next] = pose_->forward(frame, inv_depth, pose_state_);
  depth_state_ = std::move(depth_next);
  pose_state_ = std::move(pose_next);
  if (frames_seen_ == 0) pose_vec = torch::zeros_like(pose_vec);  // first frame: identity by definition
  ++frames_seen_;
  return {inv_depth, pose_vec};
}

void SequenceRunner::Reset() {
  depth_state_ = {};
  pose_state_ = {};
  frames_seen_ = 0;
}

void SequenceRunner::DetachState() {
  depth_state_ = depth_state_.Detached();
  pose_state_ = pose_state_.Detached();
}

}  // namespace rdvo::model
