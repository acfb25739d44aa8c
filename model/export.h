// Export of a model's weights to a file Python torch reads with torch.load: a pickled
// Dict[str, Tensor] (torch::pickle_save, zip format) with keys "depth.<name>" and "pose.<name>" for
// every parameter and buffer. The names match bench/model_ref.py's modules, so
// `DepthNet.load_state_dict({k[6:]: v for k, v in d.items() if k.startswith("depth.")})` works.
#pragma once

#include <ATen/core/Dict.h>
#include <torch/types.h>

#include <string>

#include "model/depth_net.h"
#include "model/pose_net.h"

namespace rdvo::model {

// Parameters + buffers of both nets, prefixed "depth." / "pose." (contiguous CPU tensors, detached).
c10::Dict<std::string, torch::Tensor> NamedTensors(const DepthNet& depth, const PoseNet& pose);

// Writes NamedTensors to `path` atomically.
void ExportForPython(const std::string& path, const DepthNet& depth, const PoseNet& pose);

// Reads a file written by ExportForPython (or by Python's torch.save of a str -> Tensor dict).
c10::Dict<std::string, torch::Tensor> ReadExported(const std::string& path);

}  // namespace rdvo::model
