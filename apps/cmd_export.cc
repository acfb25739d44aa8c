// rdvo export: a checkpoint's nets for use outside rdvo. --format dict: the weights as a Python-loadable
// name->tensor dict; onnx: single-step ONNX graphs with the ConvLSTM states as inputs and outputs (made by
// model/onnx_export.py with python3-torch's exporter); torchscript: the same steps traced from rdvo's own
// nets with LibTorch's tracer (model/interop.h). Both folder formats get a model.json describing them.
#include <gflags/gflags.h>
#include <sys/wait.h>
#include <torch/version.h>
#include <unistd.h>

#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "apps/command.h"
#include "model/checkpoint.h"
#include "model/export.h"
#include "model/interop.h"
#include "model/summary.h"
#include "rdvo_source_dir.h"

DEFINE_string(format, "dict",
              "dict: name->tensor dict for Python's torch.load (--out FILE); onnx: depth.onnx, pose.onnx and "
              "model.json (--out DIR; needs --python-bin with python3-torch and python3-onnx); torchscript: "
              "depth.pt, pose.pt and model.json (--out DIR; LibTorch only)");
DEFINE_int32(opset, 13, "ONNX opset of --format onnx: 9-17 (each checked with OpenCV 4.6's importer)");
// --checkpoint, --out and --python-bin are defined in apps/shared_flags.cc.
DECLARE_string(checkpoint);
DECLARE_string(out);
DECLARE_string(python_bin);

namespace {

namespace fs = std::filesystem;

std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

struct Output {
  int status = -1;
  std::string text;  // stdout + stderr
};

Output RunShell(const std::string& cmd) {
  Output r;
  FILE* pipe = popen((cmd + " 2>&1").c_str(), "r");
  if (!pipe) throw std::runtime_error("cannot run " + cmd);
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) r.text.append(buf, n);
  const int status = pclose(pipe);
  r.status = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return r;
}

std::string LastLine(const std::string& text) {
  std::string t = text;
  while (!t.empty() && t.back() == '\n') t.pop_back();
  const auto pos = t.rfind('\n');
  return pos == std::string::npos ? t : t.substr(pos + 1);
}

// The interpreter runs and imports torch and onnx; otherwise an error naming what is missing.
void CheckPython(const std::string& python) {
  if (RunShell(Quote(python) + " -c 'import sys'").status != 0)
    throw std::runtime_error("--python-bin " + python + ": cannot run it (is python3 installed? scripts/setup.sh)");
  for (const auto& [module, package] : {std::pair<std::string, std::string>{"torch", "python3-torch"},
                                        std::pair<std::string, std::string>{"onnx", "python3-onnx"}}) {
    const Output r = RunShell(Quote(python) + " -c 'import " + module + "'");
    if (r.status != 0)
      throw std::runtime_error(python + " cannot import " + module + " (Debian package " + package +
                               ", installed by scripts/setup.sh): " + LastLine(r.text));
  }
}

// A folder inside `parent` for the hand-over to Python, removed when done.
class WorkDir {
 public:
  explicit WorkDir(const fs::path& parent) : path_(parent / (".rdvo-export-" + std::to_string(::getpid()))) {
    fs::create_directories(path_);
  }
  ~WorkDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

nlohmann::json ExportOnnx(const rdvo::model::LoadedModel& m, const rdvo::model::StepInterface& iface,
                          const fs::path& out) {
  const std::string script = RDVO_SOURCE_DIR "/model/onnx_export.py";
  if (!fs::exists(script)) throw std::runtime_error("the ONNX export script " + script + " is missing");
  nlohmann::json j = rdvo::model::StepInterfaceJson(iface, m.config, "onnx", ".onnx");
  j["opset"] = FLAGS_opset;
  WorkDir work(out);
  const std::string weights = (work.path() / "weights.pt").string();
  const std::string spec = (work.path() / "spec.json").string();
  rdvo::model::ExportForPython(weights, m.depth, m.pose);
  rdvo::model::WriteJsonAtomic(spec, j, rdvo::files::Durability::kNoSync);
  const std::string cmd = Quote(FLAGS_python_bin) + " " + Quote(script) + " --weights " + Quote(weights) + " --spec " +
                          Quote(spec) + " --out " + Quote(out.string()) + " --opset " + std::to_string(FLAGS_opset);
  const Output r = RunShell(cmd);
  if (r.status != 0) throw std::runtime_error("ONNX export failed (" + cmd + "):\n" + r.text);
  nlohmann::json py;
  try {
    py = nlohmann::json::parse(LastLine(r.text));
  } catch (const std::exception& e) {
    throw std::runtime_error("no JSON summary from " + script + ": " + e.what() + "\n" + r.text);
  }
  j["exporter"] = {{"tool", "torch.onnx.export (model/onnx_export.py on bench/model_ref.py's nets)"},
                   {"torch", py.value("torch", "")},
                   {"onnx", py.value("onnx", "")},
                   {"checked", "onnx.checker.check_model(full_check=True); names and shapes as above"}};
  for (const char* net : {"depth", "pose"}) {
    const nlohmann::json& g = py.at("graphs").at(net);
    for (const char* key : {"ops", "nodes", "rewrites", "pad_rewrite_max_diff"}) j[net][key] = g.at(key);
  }
  return j;
}

int Run(int argc, char** argv) {
  if (FLAGS_checkpoint.empty() || FLAGS_out.empty()) {
    std::fprintf(stderr, "rdvo export: --checkpoint DIR and --out FILE are required\n");
    return 1;
  }
  if (argc > 1) {
    std::fprintf(stderr, "rdvo export: unexpected argument '%s'\n", argv[1]);
    return 1;
  }
  if (FLAGS_format != "dict" && FLAGS_format != "onnx" && FLAGS_format != "torchscript") {
    std::fprintf(stderr, "rdvo export: --format must be dict, onnx or torchscript, got '%s'\n", FLAGS_format.c_str());
    return 1;
  }
  if (FLAGS_opset < 9 || FLAGS_opset > 17) {
    std::fprintf(stderr, "rdvo export: --opset must be in 9..17 (the opsets checked with OpenCV 4.6), got %d\n",
                 FLAGS_opset);
    return 1;
  }
  try {
    const rdvo::model::LoadedModel m = rdvo::model::LoadModel(FLAGS_checkpoint);
    if (FLAGS_format == "dict") {
      rdvo::model::ExportForPython(FLAGS_out, m.depth, m.pose);
      const auto dict = rdvo::model::NamedTensors(m.depth, m.pose);
      std::printf("wrote %s: %zu tensors; %s\n", FLAGS_out.c_str(), dict.size(),
                  rdvo::model::ParameterSummary(m.config).c_str());
      std::printf("python: d = torch.load('%s')  # keys depth.* / pose.*, see bench/model_ref.py\n", FLAGS_out.c_str());
      return 0;
    }
    const fs::path out(FLAGS_out);
    if (fs::exists(out) && !fs::is_directory(out))
      throw std::runtime_error("--out " + out.string() + " exists and is not a folder");
    if (FLAGS_format == "onnx") CheckPython(FLAGS_python_bin);
    fs::create_directories(out);
    rdvo::model::DepthNet depth = m.depth;
    rdvo::model::PoseNet pose = m.pose;
    const rdvo::model::StepInterface iface = rdvo::model::DescribeStepInterface(depth, pose);
    nlohmann::json j;
    if (FLAGS_format == "onnx") {
      j = ExportOnnx(m, iface, out);
    } else {
      rdvo::model::ExportTorchScript(out.string(), depth, pose, iface);
      j = rdvo::model::StepInterfaceJson(iface, m.config, "torchscript", ".pt");
      j["exporter"] = {{"tool", "torch::jit::tracer::trace of rdvo's nets (model/interop.h)"},
                       {"libtorch", std::to_string(TORCH_VERSION_MAJOR) + "." + std::to_string(TORCH_VERSION_MINOR) +
                                        "." + std::to_string(TORCH_VERSION_PATCH)}};
      j["signature"] = "forward(*inputs) -> tuple(outputs), positional, in the order listed";
    }
    // Last: a folder with model.json holds a complete export (each file is written atomically).
    rdvo::model::WriteJsonAtomic((out / "model.json").string(), j);
    const std::string ext = FLAGS_format == "onnx" ? ".onnx" : ".pt";
    const std::string opset = FLAGS_format == "onnx" ? ", opset " + std::to_string(FLAGS_opset) : "";
    std::printf("wrote %s/{depth%s,pose%s,model.json}: %s, %lldx%lld, %zu + %zu state tensors%s\n",
                out.string().c_str(), ext.c_str(), ext.c_str(), FLAGS_format.c_str(),
                static_cast<long long>(iface.height), static_cast<long long>(iface.width),
                iface.depth.inputs.size() - iface.depth.first_state_input,
                iface.pose.inputs.size() - iface.pose.first_state_input, opset.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo export: %s\n", e.what());
    return 1;
  }
  return 0;
}

}  // namespace

RDVO_REGISTER_COMMAND("export",
                      "A checkpoint's nets for use outside rdvo: weights dict, ONNX graphs or TorchScript modules",
                      "rdvo export --checkpoint CKPT --out FILE | --format onnx|torchscript --out DIR [--opset N]",
                      Run);
