// Running DepthNet + PoseNet over sequences, carrying both nets' ConvLSTM states frame by frame.
//
// At every frame t: xi_t, depth_state = DepthNet(I_t, depth_state);
//                   p_t, pose_state = PoseNet(I_t, xi_t, pose_state).
// The first frame's pose is defined as identity (pose_vec row 0 = zeros): frame 0 has no previous view.
// Frame 0 still updates the pose net's state, which is how the net sees the previous frame at t = 1.
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <vector>

#include "model/depth_net.h"
#include "model/pose_net.h"
#include "model/precision.h"

namespace rdvo::model {

struct SequenceOutput {
  torch::Tensor inv_depth;  // [B,T,1,H,W]
  torch::Tensor pose_vec;   // [B,T,6], row t = P_{t->t-1} as [t, r]; row 0 is zeros = identity
  // [B,6]: the pose net's own output at frame 0 (which row 0 replaces by the identity); the released
  // code's self-warp term trains it towards no motion (train/losses.h, self_weight).
  torch::Tensor first_raw_pose_vec;
};

// Both nets' run-time precision (model/precision.h), as a pair always runs.
void SetPrecision(DepthNet& depth, PoseNet& pose, Precision p);

// images [B,T,3,H,W] in [0,1], any B >= 1 and T >= 1.
SequenceOutput RunSequence(DepthNet& depth, PoseNet& pose, const torch::Tensor& images);

struct ForwardBackwardOutput {
  SequenceOutput forward;   // the sequence in time order
  // The reversed sequence S_bw: index k is original frame T-1-k; pose row k is P_{k->k-1} in the
  // reversed order (i.e. maps original frame T-1-k into original frame T-k); row 0 is identity.
  SequenceOutput backward;
};

// Runs images and flip(images, T) as one batch of 2B through the shared weights and splits the halves;
// with ModelConfig::bn_separate_passes as two passes of B (images first, then the reversed sequence).
ForwardBackwardOutput RunForwardBackward(DepthNet& depth, PoseNet& pose, const torch::Tensor& images);

// Streaming inference: keeps both nets' states across calls. Under --precision bf16 the runner keeps
// the nets' bf16 weight casts for its lifetime (model::CastCacheScope): do not change the weights while a
// runner lives (RunSequence makes one per call, so a training step's optimiser update is outside it).
class SequenceRunner {
 public:
  SequenceRunner(DepthNet depth, PoseNet pose) : depth_(std::move(depth)), pose_(std::move(pose)) {}
  struct StepOutput {
    torch::Tensor inv_depth;  // [B,1,H,W]
    torch::Tensor pose_vec;   // [B,6], P_{t->t-1}; zeros (identity) at the first frame after Reset()
    torch::Tensor raw_first_pose_vec;  // [B,6] the net's raw output at the first frame after Reset(), else undefined
  };
  // frame [B,3,H,W]; B, H, W must stay fixed until Reset().
  StepOutput Step(const torch::Tensor& frame);
  void Reset();
  int64_t frames_seen() const { return frames_seen_; }
  // Detach the carried states from autograd (call between truncated-BPTT chunks).
  void DetachState();
  const DepthState& depth_state() const { return depth_state_; }
  const PoseState& pose_state() const { return pose_state_; }

 private:
  CastCacheScope cast_cache_;
  DepthNet depth_;
  PoseNet pose_;
  DepthState depth_state_;
  PoseState pose_state_;
  int64_t frames_seen_ = 0;
};

// Streaming inference with a bounded context: the output at frame t is what SequenceRunner gives for frame t
// when started from fresh states at frame t - context + 1 (at frame 0 near the start), i.e. the last frame
// of a `context`-frame window: the situation the nets were trained in. The `context` overlapping windows
// run as one batch of `context` rows (oldest first; the newest starts from zero states each frame), so a
// frame costs `context` network steps but only one call per net. context = 0: unbounded, the same as
// SequenceRunner (one row, states carried for ever). context = 1 is single-view (no pose: identity).
class ContextRunner {
 public:
  ContextRunner(DepthNet depth, PoseNet pose, int64_t context);
  // frame [1,3,H,W]; H, W fixed until Reset(). Returns the output row (batch 1).
  SequenceRunner::StepOutput Step(const torch::Tensor& frame);
  void Reset();
  int64_t context() const { return context_; }
  // Frames the output window had seen before the next Step (0: that step's pose is identity by definition).
  int64_t history() const { return window_frames_.empty() ? 0 : window_frames_.front(); }

 private:
  CastCacheScope cast_cache_;  // as SequenceRunner's
  DepthNet depth_;
  PoseNet pose_;
  int64_t context_;
  DepthState depth_state_;  // one row per open window, oldest first
  PoseState pose_state_;
  std::vector<int64_t> window_frames_;  // frames each open window has seen
};

}  // namespace rdvo::model
