#include "model/sequence.h"

#include "model/shared_weight_conv.h"

#include <vector>

namespace rdvo::model {

void SetPrecision(DepthNet& depth, PoseNet& pose, Precision p) {
  depth->set_precision(p);
  pose->set_precision(p);
}

SequenceOutput RunSequence(DepthNet& depth, PoseNet& pose, const torch::Tensor& images) {
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3 && images.size(0) >= 1 && images.size(1) >= 1,
              "RunSequence: expected images [B,T,3,H,W] with B, T >= 1, got ", images.sizes());
  const int64_t T = images.size(1);
  // One weight gradient per large shared convolution for the whole sequence (model/shared_weight_conv.h).
  SharedWeightConvScope shared_weights;
  SequenceRunner runner(depth, pose);
  std::vector<torch::Tensor> inv_depth, pose_vec;
  inv_depth.reserve(T);
  pose_vec.reserve(T);
  torch::Tensor first_raw;
  for (int64_t t = 0; t < T; ++t) {
    auto out = runner.Step(images.select(1, t));
    inv_depth.push_back(std::move(out.inv_depth));
    pose_vec.push_back(std::move(out.pose_vec));
    if (t == 0) first_raw = std::move(out.raw_first_pose_vec);
  }
  return {torch::stack(inv_depth, 1), torch::stack(pose_vec, 1), first_raw};
}

ForwardBackwardOutput RunForwardBackward(DepthNet& depth, PoseNet& pose, const torch::Tensor& images) {
  TORCH_CHECK(images.dim() == 5 && images.size(2) == 3, "RunForwardBackward: expected images [B,T,3,H,W], got ",
              images.sizes());
  const int64_t B = images.size(0);
  if (depth->config().bn_separate_passes || pose->config().bn_separate_passes) {
    // Two passes (the released code's two unrolled graphs): BatchNorm sees batches of B, and its running
    // statistics are updated by the forward pass first, then by the reversed one.
    ForwardBackwardOutput out;
    out.forward = RunSequence(depth, pose, images);
    out.backward = RunSequence(depth, pose, images.flip({1}));
    return out;
  }
  const SequenceOutput both = RunSequence(depth, pose, torch::cat({images, images.flip({1})}, 0));
  ForwardBackwardOutput out;
  out.forward = {both.inv_depth.narrow(0, 0, B), both.pose_vec.narrow(0, 0, B), both.first_raw_pose_vec.narrow(0, 0, B)};
  out.backward = {both.inv_depth.narrow(0, B, B), both.pose_vec.narrow(0, B, B),
                  both.first_raw_pose_vec.narrow(0, B, B)};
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
  torch::Tensor raw_first;
  if (frames_seen_ == 0) {  // first frame: identity by definition (the raw output is kept for the self-warp)
    raw_first = pose_vec;
    pose_vec = torch::zeros_like(pose_vec);
  }
  ++frames_seen_;
  return {inv_depth, pose_vec, raw_first};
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

namespace {
// The state with one more row of zeros at the end (a window starting at this frame).
RecurrentState WithZeroRow(const RecurrentState& s) {
  RecurrentState out;
  out.levels.reserve(s.levels.size());
  for (const auto& l : s.levels)
    out.levels.push_back({torch::cat({l.h, torch::zeros_like(l.h.narrow(0, 0, 1))}, 0),
                          torch::cat({l.c, torch::zeros_like(l.c.narrow(0, 0, 1))}, 0)});
  return out;
}
}  // namespace

ContextRunner::ContextRunner(DepthNet depth, PoseNet pose, int64_t context)
    : depth_(std::move(depth)), pose_(std::move(pose)), context_(context) {
  TORCH_CHECK(context >= 0, "ContextRunner: context must be >= 0 (0 = unbounded), got ", context);
}

SequenceRunner::StepOutput ContextRunner::Step(const torch::Tensor& frame) {
  TORCH_CHECK(frame.dim() == 4 && frame.size(0) == 1 && frame.size(1) == 3,
              "ContextRunner::Step: expected frame [1,3,H,W], got ", frame.sizes());
  // Open a window at this frame unless the one unbounded window is already running.
  const bool open = context_ > 0 || window_frames_.empty();
  if (open) {
    if (!window_frames_.empty()) {  // an empty state is all zeros: nothing to append to
      depth_state_ = WithZeroRow(depth_state_);
      pose_state_ = WithZeroRow(pose_state_);
    }
    window_frames_.push_back(0);
  }
  const int64_t rows = static_cast<int64_t>(window_frames_.size());
  const torch::Tensor x = frame.expand({rows, frame.size(1), frame.size(2), frame.size(3)});
  auto [inv_depth, depth_next] = depth_->forward(x, depth_state_);
  auto [pose_vec, pose_next] = pose_->forward(x, inv_depth, pose_state_);
  SequenceRunner::StepOutput out{inv_depth.narrow(0, 0, 1), pose_vec.narrow(0, 0, 1)};
  if (window_frames_.front() == 0) out.pose_vec = torch::zeros_like(out.pose_vec);  // first frame: identity
  depth_state_ = std::move(depth_next);
  pose_state_ = std::move(pose_next);
  for (auto& n : window_frames_) ++n;
  if (context_ > 0 && window_frames_.front() == context_) {  // the oldest window is complete: close it
    window_frames_.erase(window_frames_.begin());
    if (window_frames_.empty()) {
      depth_state_ = {};
      pose_state_ = {};
    } else {
      depth_state_ = depth_state_.Slice(1, rows - 1);
      pose_state_ = pose_state_.Slice(1, rows - 1);
    }
  }
  return out;
}

void ContextRunner::Reset() {
  depth_state_ = {};
  pose_state_ = {};
  window_frames_.clear();
}

}  // namespace rdvo::model
