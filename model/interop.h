// Models outside rdvo: the single-step interface of both nets, with the ConvLSTM states as explicit
// inputs and outputs, shared by `rdvo export --format onnx` (graphs made by model/onnx_export.py from
// bench/model_ref.py's nets) and `--format torchscript` (traced here from rdvo's own nets).
//
//   depth: (image [1,3,H,W], h0, c0, ..., h6, c6) -> (inv_depth [1,1,H,W], h0_next, c0_next, ..., c6_next)
//   pose:  (image, inv_depth, h0, c0, ..., h6, c6) -> (pose_vec [1,6], h0_next, ..., c6_next)
//
// h_l / c_l: the hidden and cell state of encoder level l's ConvLSTM, zeros at the first frame; each
// X_next is the next frame's X. This is model::SequenceRunner's step, except that SequenceRunner sets
// the first frame's pose to identity (zeros) and skips the zero state's half of the first gate
// convolution (the same value up to float rounding, conv_lstm.cc).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "model/config.h"
#include "model/conv_lstm.h"
#include "model/depth_net.h"
#include "model/pose_net.h"

namespace rdvo::model {

struct TensorSpec {
  std::string name;
  std::vector<int64_t> shape;
};

struct StepSpec {
  std::string net;  // "depth" | "pose"
  std::vector<TensorSpec> inputs;
  std::vector<TensorSpec> outputs;
  int first_state_input = 0;  // inputs[first_state_input...] and outputs[1...] are the states h0, c0, ...
};

struct StepInterface {
  int64_t height = 0, width = 0;
  StepSpec depth, pose;
};

// Batch 1 at the config's height x width; the state shapes come from one step of each net (no grad).
StepInterface DescribeStepInterface(DepthNet& depth, PoseNet& pose);

// The model.json written next to the exported files: format, files, every input and output (name,
// shape), the state rule, the first-frame pose rule, the input image convention (RGB in [0, 1], resized
// as rdvo infer does), the intrinsics note, the pose parameterisation and the model config. `format`
// "onnx" | "torchscript"; `extension` ".onnx" | ".pt" names the files depth<ext> and pose<ext>.
nlohmann::json StepInterfaceJson(const StepInterface& iface, const ModelConfig& config, const std::string& format,
                                 const std::string& extension);

// States as the flat tensor list of the interface (h0, c0, h1, ...) and back.
std::vector<torch::Tensor> FlattenState(const RecurrentState& state);
RecurrentState UnflattenState(const std::vector<torch::Tensor>& flat, size_t begin = 0);

// Traces one step of each net with LibTorch's tracer (torch::jit::tracer::trace: a header LibTorch ships
// but does not document as API) into TorchScript modules holding the nets' parameters and buffers as
// attributes, with forward(image, h0, c0, ...) as in the interface; writes dir/depth.pt and dir/pose.pt
// (atomically). They load with torch::jit::load / torch.jit.load alone. Shapes are fixed to the interface's.
void ExportTorchScript(const std::string& dir, DepthNet& depth, PoseNet& pose, const StepInterface& iface);

}  // namespace rdvo::model
