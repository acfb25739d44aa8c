#include "model/export.h"

#include <fstream>
#include <iterator>
#include <stdexcept>

#include "common/atomic_file.h"
#include "model/checkpoint.h"

namespace rdvo::model {

c10::Dict<std::string, torch::Tensor> NamedTensors(const DepthNet& depth, const PoseNet& pose) {
  c10::Dict<std::string, torch::Tensor> dict;
  auto add = [&](const std::string& prefix, const torch::nn::Module& m) {
    for (const auto& item : m.named_parameters(true))
      dict.insert(prefix + item.key(), item.value().detach().cpu().contiguous());
    for (const auto& item : m.named_buffers(true))
      dict.insert(prefix + item.key(), item.value().detach().cpu().contiguous());
  };
  add("depth.", *depth);
  add("pose.", *pose);
  return dict;
}

void ExportForPython(const std::string& path, const DepthNet& depth, const PoseNet& pose) {
  const std::vector<char> bytes = torch::pickle_save(c10::IValue(NamedTensors(depth, pose)));
  files::WriteFileAtomic(path, std::string_view(bytes.data(), bytes.size()));
}

c10::Dict<std::string, torch::Tensor> ReadExported(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open " + path);
  const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  try {
    const c10::IValue v = torch::pickle_load(bytes);
    if (!v.isGenericDict()) throw std::runtime_error(path + ": not a dict of tensors");
    c10::Dict<std::string, torch::Tensor> out;
    for (const auto& item : v.toGenericDict()) out.insert(item.key().toStringRef(), item.value().toTensor());
    return out;
  } catch (const c10::Error& e) {
    throw std::runtime_error("cannot read " + path + ": " + e.what_without_backtrace());
  }
}

}  // namespace rdvo::model
