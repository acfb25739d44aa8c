#include "model/checkpoint.h"

#include "common/atomic_file.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

namespace rdvo::model {
namespace fs = std::filesystem;

namespace {

std::shared_ptr<torch::nn::Module> Wrap(const DepthNet& depth, const PoseNet& pose) {
  auto root = std::make_shared<torch::nn::Module>("RdvoModel");
  root->register_module("depth", depth);
  root->register_module("pose", pose);
  return root;
}

}  // namespace

// See checkpoint.h. libtorch 1.13 writes the zip's end record from ~PyTorchStreamWriter, so a failed
// write (disk full) thrown through its writer callback would escape a destructor and terminate the
// process; here the callback never fails towards libtorch: it records the first error, and the caller
// rethrows it once save_to has returned. The AtomicFile removes its temporary on every failure path.
void SaveArchiveChecked(torch::serialize::OutputArchive& archive, const std::string& path,
                        files::Durability durability) {
  files::AtomicFile file(path, durability);
  std::exception_ptr error;
  archive.save_to([&](const void* data, size_t n) -> size_t {
    if (!error && n > 0) {
      try {
        file.Write(data, n);
      } catch (...) {
        error = std::current_exception();
      }
    }
    return n;
  });
  if (error) std::rethrow_exception(error);
  file.Commit();
}

void WriteJsonAtomic(const std::string& path, const nlohmann::json& j, files::Durability durability) {
  files::WriteFileAtomic(path, j.dump(2) + "\n", durability);
}

void SaveModel(const std::string& dir, const ModelConfig& config, const DepthNet& depth, const PoseNet& pose,
               files::Durability durability) {
  config.Check();
  CheckConfigMatches(config, depth->config(), "SaveModel(" + dir + "): depth net");
  CheckConfigMatches(config, pose->config(), "SaveModel(" + dir + "): pose net");
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw std::runtime_error("cannot create checkpoint directory " + dir + ": " + ec.message());

  const std::string model_path = (fs::path(dir) / "model.pt").string();
  try {
    torch::serialize::OutputArchive archive;
    Wrap(depth, pose)->save(archive);
    SaveArchiveChecked(archive, model_path, durability);
  } catch (const c10::Error& e) {
    throw std::runtime_error("cannot write " + model_path + ": " + e.what_without_backtrace());
  }

  // Keep other components' keys in config.json.
  const std::string config_path = (fs::path(dir) / "config.json").string();
  nlohmann::json j = nlohmann::json::object();
  if (fs::exists(config_path)) {
    std::ifstream in(config_path);
    try {
      in >> j;
    } catch (const nlohmann::json::exception& e) {
      throw std::runtime_error("existing " + config_path + " is not valid JSON: " + e.what());
    }
    if (!j.is_object()) j = nlohmann::json::object();
  }
  j["model"] = config.ToJson();
  WriteJsonAtomic(config_path, j, durability);
}

ModelConfig LoadModelConfig(const std::string& dir) {
  const std::string config_path = (fs::path(dir) / "config.json").string();
  std::ifstream in(config_path);
  if (!in) throw std::runtime_error("cannot open " + config_path + " (is " + dir + " a model checkpoint?)");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(config_path + " is not valid JSON: " + e.what());
  }
  if (!j.is_object() || !j.contains("model"))
    throw std::runtime_error(config_path + " has no \"model\" entry");
  try {
    return ModelConfig::FromJson(j.at("model"));
  } catch (const std::exception& e) {
    throw std::runtime_error(config_path + ": " + e.what());
  }
}

LoadedModel LoadModel(const std::string& dir) {
  LoadedModel m;
  m.config = LoadModelConfig(dir);
  m.depth = DepthNet(m.config);
  m.pose = PoseNet(m.config);
  auto root = Wrap(m.depth, m.pose);
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto& item : root->named_parameters()) shapes[item.key()] = item.value().sizes().vec();
  for (const auto& item : root->named_buffers()) shapes[item.key()] = item.value().sizes().vec();

  const std::string model_path = (fs::path(dir) / "model.pt").string();
  if (!fs::exists(model_path)) throw std::runtime_error("missing " + model_path);
  try {
    torch::serialize::InputArchive archive;
    archive.load_from(model_path);
    root->load(archive);
  } catch (const c10::Error& e) {
    throw std::runtime_error("cannot load " + model_path + " (for the config in " + dir +
                             "/config.json): " + e.what_without_backtrace());
  }
  auto check = [&](const std::string& name, const torch::Tensor& t) {
    if (t.sizes().vec() != shapes.at(name)) {
      std::ostringstream os;
      os << model_path << ": tensor " << name << " has shape " << t.sizes() << " but config.json implies "
         << c10::IntArrayRef(shapes.at(name));
      throw std::runtime_error(os.str());
    }
  };
  for (const auto& item : root->named_parameters()) check(item.key(), item.value());
  for (const auto& item : root->named_buffers()) check(item.key(), item.value());
  m.depth->eval();
  m.pose->eval();
  return m;
}

void CheckConfigMatches(const ModelConfig& expected, const ModelConfig& found, const std::string& where) {
  const nlohmann::json a = expected.ToJson(), b = found.ToJson();
  if (a == b) return;
  std::string diff;
  for (auto it = a.begin(); it != a.end(); ++it) {
    const auto other = b.find(it.key());
    if (other == b.end() || *other != it.value()) {
      diff += "\n  " + it.key() + ": expected " + it.value().dump() + ", found " +
              (other == b.end() ? std::string("(missing)") : other->dump());
    }
  }
  throw std::runtime_error(where + ": model config mismatch:" + diff);
}

}  // namespace rdvo::model
