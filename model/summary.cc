#include "model/summary.h"

#include <cstdio>
#include <sstream>

namespace rdvo::model {

ParameterCounts CountModelParameters(const DepthNet& depth, const PoseNet& pose) {
  return {CountParameters(*depth), CountParameters(*pose)};
}

ParameterCounts CountModelParameters(const ModelConfig& config) {
  return CountModelParameters(DepthNet(config), PoseNet(config));
}

std::string ParameterSummary(const ModelConfig& config) {
  const ParameterCounts n = CountModelParameters(config);
  char buf[256];
  std::snprintf(buf, sizeof(buf), "%s: DepthNet %.3f M, PoseNet %.3f M, total %.3f M (%dx%d, width_mult %g, norm %s)",
                config.name.c_str(), n.depth / 1e6, n.pose / 1e6, n.total() / 1e6, config.height, config.width,
                config.width_mult, ToString(config.norm).c_str());
  return buf;
}

std::string DescribeModel(const ModelConfig& config, const DepthNet& depth, const PoseNet& pose) {
  std::ostringstream os;
  os << "config: " << config.ToJson().dump() << "\n";
  auto net = [&](const std::string& name, const torch::nn::Module& m) {
    os << name << " (" << CountParameters(m) << " parameters)\n";
    for (const auto& child : m.named_children()) {
      os << "  " << child.key() << ": " << CountParameters(*child.value()) << "\n";
      for (const auto& p : child.value()->named_parameters(true))
        os << "    " << p.key() << " " << p.value().sizes() << "\n";
    }
  };
  net("depth", *depth);
  net("pose", *pose);
  os << ParameterSummary(config) << "\n";
  return os.str();
}

}  // namespace rdvo::model
