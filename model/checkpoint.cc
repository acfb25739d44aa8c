#include "model/checkpoint.h"

#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>

namespace rdvo::model {
namespace fs = std::filesystem;

namespace {

std::string TempName(const std::string& path) {
  return path + ".tmp." + std::to_string(::getpid());
}

std::shared_ptr<torch::nn::Module> Wrap(const DepthNet& depth, const PoseNet& pose) {
  auto root = std::make_shared<torch::nn::Module>("RdvoModel");
  root->register_module("depth", depth);
  root->register_module("pose", pose);
  return root;
}

}  // namespace

// See checkpoint.h. Writes via a temp name + rename, with every write checked. libtorch 1.13 writes
// the zip's end record from ~PyTorchStreamWriter, so a failed write to a file (disk full) would throw
// from a destructor and terminate the process; here the writer callback never fails towards libtorch,
// records the first OS error and the caller throws it (naming the file and errno's cause) afterwards.
void SaveArchiveChecked(torch::serialize::OutputArchive& archive, const std::string& path) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  FILE* f = std::fopen(tmp.c_str(), "wb");
  if (!f) throw std::runtime_error("cannot open " + tmp + " for writing: " + std::strerror(errno));
  int err = 0;
  archive.save_to([&](const void* data, size_t n) -> size_t {
    if (!err && n > 0 && std::fwrite(data, 1, n, f) != n) err = errno ? errno : EIO;
    return n;
  });
  if (std::fflush(f) != 0 && !err) err = errno ? errno : EIO;
  if (std::fclose(f) != 0 && !err) err = errno ? errno : EIO;
  std::error_code ec;
  if (err) {
    fs::remove(tmp, ec);
    throw std::runtime_error("cannot write " + path + ": " + std::strerror(err));
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp);
    throw std::runtime_error("cannot rename " + tmp + " to " + path + ": " + ec.message());
  }
}

void WriteFileAtomic(const std::string& path, const std::string& bytes) {
  const std::string tmp = TempName(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error("cannot open " + tmp + " for writing");
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) throw std::runtime_error("write failed for " + tmp);
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) {
    fs::remove(tmp);
    throw std::runtime_error("cannot rename " + tmp + " to " + path + ": " + ec.message());
  }
}

void WriteJsonAtomic(const std::string& path, const nlohmann::json& j) { WriteFileAtomic(path, j.dump(2) + "\n"); }

void SaveModel(const std::string& dir, const ModelConfig& config, const DepthNet& depth, const PoseNet& pose) {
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
    SaveArchiveChecked(archive, model_path);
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
  WriteJsonAtomic(config_path, j);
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
