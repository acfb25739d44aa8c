#include "model/interop.h"

#include <torch/csrc/jit/frontend/tracer.h>
#include <torch/csrc/jit/passes/fixup_trace_scope_blocks.h>
#include <torch/csrc/jit/passes/normalize_ops.h>
#include <torch/script.h>

#include <filesystem>
#include <functional>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "common/atomic_file.h"

namespace rdvo::model {
namespace {

using Step = std::function<std::vector<torch::Tensor>(const std::vector<torch::Tensor>&)>;

void AddStates(const RecurrentState& state, const std::string& suffix, std::vector<TensorSpec>* specs) {
  for (size_t l = 0; l < state.levels.size(); ++l) {
    specs->push_back({"h" + std::to_string(l) + suffix, state.levels[l].h.sizes().vec()});
    specs->push_back({"c" + std::to_string(l) + suffix, state.levels[l].c.sizes().vec()});
  }
}

nlohmann::json SpecJson(const StepSpec& spec, const std::string& file) {
  auto list = [](const std::vector<TensorSpec>& specs) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& t : specs) a.push_back({{"name", t.name}, {"shape", t.shape}, {"dtype", "float32"}});
    return a;
  };
  return {{"file", file},
          {"inputs", list(spec.inputs)},
          {"outputs", list(spec.outputs)},
          {"first_state_input", spec.first_state_input},
          {"first_state_output", 1},
          {"levels", (spec.inputs.size() - spec.first_state_input) / 2}};
}

// A torch::jit::Module with `m`'s children, parameters and buffers: the same tensors (not copies), so that
// the tracer, which looks tensors up by identity, records them as attribute reads of `self`.
torch::jit::Module Mirror(const torch::nn::Module& m, const std::string& type,
                          const std::shared_ptr<torch::jit::CompilationUnit>& cu) {
  torch::jit::Module j(c10::QualifiedName("__torch__.rdvo." + type), cu, /*shouldMangle=*/true);
  for (const auto& p : m.named_parameters(/*recurse=*/false)) j.register_parameter(p.key(), p.value(), false);
  for (const auto& b : m.named_buffers(/*recurse=*/false)) j.register_buffer(b.key(), b.value());
  for (const auto& c : m.named_children()) j.register_module(c.key(), Mirror(*c.value(), type + "_" + c.key(), cu));
  return j;
}

// What Python's torch.jit.trace does for a module (torch/csrc/jit/python/script_init.cpp,
// _create_method_from_trace): trace with `self` as the first graph input, then make the graph its forward.
torch::jit::Module TraceStep(const torch::nn::Module& net, const std::string& type, const StepSpec& spec,
                             const Step& step) {
  auto cu = std::make_shared<torch::jit::CompilationUnit>();
  torch::jit::Module self(c10::QualifiedName("__torch__.rdvo." + type), cu, /*shouldMangle=*/false);
  self.register_module("net", Mirror(net, type + "Net", cu));
  torch::jit::Stack inputs;
  std::vector<std::string> names;
  for (const auto& t : spec.inputs) {
    inputs.emplace_back(torch::zeros(t.shape));
    names.push_back(t.name);
  }
  torch::NoGradGuard no_grad;
  auto traced = torch::jit::tracer::trace(
      std::move(inputs),
      [&](torch::jit::Stack in) {
        std::vector<torch::Tensor> x;
        for (const auto& v : in) x.push_back(v.toTensor());
        const std::vector<torch::Tensor> out = step(x);
        return torch::jit::Stack{c10::ivalue::Tuple::create(std::vector<c10::IValue>(out.begin(), out.end()))};
      },
      [](const torch::autograd::Variable&) { return std::string(); }, /*strict=*/true, /*force_outplace=*/false, &self,
      names);
  std::shared_ptr<torch::jit::Graph> graph = traced.first->graph;
  torch::jit::FixupTraceScopeBlocks(graph, &self);
  torch::jit::NormalizeOps(graph);
  torch::jit::Function* forward = cu->create_function(c10::QualifiedName(*self.type()->name(), "forward"), graph);
  self.type()->addMethod(forward);
  return self;
}

void SaveModule(const torch::jit::Module& m, const std::string& path) {
  std::ostringstream bytes;
  m.save(bytes);
  files::WriteFileAtomic(path, bytes.str());
}

}  // namespace

std::vector<torch::Tensor> FlattenState(const RecurrentState& state) {
  std::vector<torch::Tensor> flat;
  for (const auto& s : state.levels) {
    flat.push_back(s.h);
    flat.push_back(s.c);
  }
  return flat;
}

RecurrentState UnflattenState(const std::vector<torch::Tensor>& flat, size_t begin) {
  if (flat.size() < begin || (flat.size() - begin) % 2 != 0)
    throw std::invalid_argument("UnflattenState: expected pairs (h, c) after index " + std::to_string(begin) +
                                ", got " + std::to_string(flat.size()) + " tensors");
  RecurrentState s;
  for (size_t i = begin; i < flat.size(); i += 2) s.levels.push_back({flat[i], flat[i + 1]});
  return s;
}

StepInterface DescribeStepInterface(DepthNet& depth, PoseNet& pose) {
  if (depth->is_training() || pose->is_training())
    throw std::invalid_argument(
        "DescribeStepInterface: the nets must be in eval mode (exported graphs use running "
        "statistics)");
  const ModelConfig& c = depth->config();
  StepInterface iface;
  iface.height = c.height;
  iface.width = c.width;
  torch::NoGradGuard no_grad;
  const torch::Tensor image = torch::zeros({1, 3, c.height, c.width});
  const auto [xi, depth_state] = depth->forward(image);
  const auto [pose_vec, pose_state] = pose->forward(image, xi);

  iface.depth.net = "depth";
  iface.depth.inputs = {{"image", image.sizes().vec()}};
  iface.depth.first_state_input = 1;
  AddStates(depth_state, "", &iface.depth.inputs);
  iface.depth.outputs = {{"inv_depth", xi.sizes().vec()}};
  AddStates(depth_state, "_next", &iface.depth.outputs);

  iface.pose.net = "pose";
  iface.pose.inputs = {{"image", image.sizes().vec()}, {"inv_depth", xi.sizes().vec()}};
  iface.pose.first_state_input = 2;
  AddStates(pose_state, "", &iface.pose.inputs);
  iface.pose.outputs = {{"pose_vec", pose_vec.sizes().vec()}};
  AddStates(pose_state, "_next", &iface.pose.outputs);
  return iface;
}

nlohmann::json StepInterfaceJson(const StepInterface& iface, const ModelConfig& config, const std::string& format,
                                 const std::string& extension) {
  const nlohmann::json cfg = config.ToJson();
  nlohmann::json j;
  j["format"] = format;
  j["producer"] = "rdvo export";
  j["resolution"] = {{"height", iface.height}, {"width", iface.width}};
  j["image"] =
      "RGB, float32 in [0, 1], [1, 3, height, width]; rdvo infer resizes a frame to height x width "
      "with cv::resize(INTER_AREA) and divides by 255 (eval::FrameToTensor)";
  j["intrinsics"] =
      "the nets take no intrinsics; they were trained on frames resized to height x width, and their "
      "depth and motion scale belong to the training camera's field of view at that size. Scale a "
      "camera matrix with the resize: fx' = fx * width / W_src, cx' = (cx + 0.5) * width / W_src - "
      "0.5 (fy, cy likewise with height)";
  j["depth"] = SpecJson(iface.depth, "depth" + extension);
  j["pose"] = SpecJson(iface.pose, "pose" + extension);
  j["state"] =
      "inputs h<l>, c<l>: hidden and cell state of encoder level l's ConvLSTM (l = 0..6), zeros at the "
      "first frame and after a reset; outputs h<l>_next, c<l>_next are the next frame's h<l>, c<l>. The "
      "depth and pose nets keep separate states";
  j["order"] = "per frame: inv_depth = depth(image, depth states); pose_vec = pose(image, inv_depth, pose states)";
  j["outputs"] = {{"inv_depth", "xi = 1 / Z in 1/m (depth Z = 1 / xi)"},
                  {"pose_vec",
                   "[tx, ty, tz, r0, r1, r2] of P_{t->t-1} = T_{t-1}_t (maps points of frame t into frame t-1): "
                   "T = [R | t], R = " +
                       std::string(config.rotation == geometry::RotationParam::kEuler
                                       ? "Rx(r0) Ry(r1) Rz(r2) (Euler angles in radians)"
                                       : "exp([r]x) (axis-angle vector in radians)") +
                       ", t in the unit of Z = 1 / inv_depth. The first frame's pose is identity by definition: rdvo "
                       "discards the net's output there (the step still updates the pose states)"}};
  j["pose_refinement"] = config.pose_refine_iterations > 0
                             ? "rdvo infer refines each pose by direct image alignment when given the intrinsics "
                               "(model/README.md, pose_refine_iterations = " +
                                   std::to_string(config.pose_refine_iterations) +
                                   "); these graphs give the pose "
                                   "net's own output"
                             : "none (pose_refine_iterations = 0)";
  j["model"] = cfg;
  return j;
}

void ExportTorchScript(const std::string& dir, DepthNet& depth, PoseNet& pose, const StepInterface& iface) {
  if (depth->is_training() || pose->is_training())
    throw std::invalid_argument("ExportTorchScript: the nets must be in eval mode");
  std::filesystem::create_directories(dir);
  const torch::jit::Module d = TraceStep(*depth, "DepthStep", iface.depth, [&](const std::vector<torch::Tensor>& in) {
    const auto [xi, state] = depth->forward(in[0], UnflattenState(in, 1));
    std::vector<torch::Tensor> out{xi};
    for (const auto& t : FlattenState(state)) out.push_back(t);
    return out;
  });
  const torch::jit::Module p = TraceStep(*pose, "PoseStep", iface.pose, [&](const std::vector<torch::Tensor>& in) {
    const auto [pv, state] = pose->forward(in[0], in[1], UnflattenState(in, 2));
    std::vector<torch::Tensor> out{pv};
    for (const auto& t : FlattenState(state)) out.push_back(t);
    return out;
  });
  SaveModule(d, (std::filesystem::path(dir) / "depth.pt").string());
  SaveModule(p, (std::filesystem::path(dir) / "pose.pt").string());
}

}  // namespace rdvo::model
