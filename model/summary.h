// Human-readable description of a model: per-net and per-layer parameter counts (used by
// `rdvo inspect`, `rdvo bench model` and the README's parameter table).
#pragma once

#include <cstdint>
#include <string>

#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"

namespace rdvo::model {

struct ParameterCounts {
  int64_t depth = 0;
  int64_t pose = 0;
  int64_t total() const { return depth + pose; }
};
ParameterCounts CountModelParameters(const DepthNet& depth, const PoseNet& pose);
// Builds the nets of `config` (random init) and counts their parameters.
ParameterCounts CountModelParameters(const ModelConfig& config);

// One line per config: "paper: DepthNet 41.65 M, PoseNet 37.31 M, total 78.96 M (128x416, ...)".
std::string ParameterSummary(const ModelConfig& config);
// Config, every top-level layer with its parameter shapes and counts, per-net totals.
std::string DescribeModel(const ModelConfig& config, const DepthNet& depth, const PoseNet& pose);

}  // namespace rdvo::model
