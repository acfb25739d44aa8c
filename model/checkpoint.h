// Model checkpoints: a DIRECTORY holding
//   model.pt    - torch::save (serialize::OutputArchive) of a module with children "depth" and "pose",
//                 i.e. the optimizer-free parameters + buffers named depth.* and pose.*;
//   config.json - {"model": ModelConfig::ToJson(), ...}; other components may add top-level keys, which
//                 SaveModel preserves.
// Training adds optimizer.pt and trainer_state.json in the same directory. Every file is written to a
// temporary name in the directory, fsync'd and renamed into place (common/atomic_file.h).
#pragma once

#include <nlohmann/json.hpp>

#include <string>

#include "common/atomic_file.h"
#include "model/config.h"
#include "model/depth_net.h"
#include "model/pose_net.h"

namespace torch::serialize {
class OutputArchive;
}

namespace rdvo::model {

// `durability`: files::Durability::kNoSync only for a caller that syncs the files itself later (the
// trainer's stop-signal checkpoint, train/checkpoint_dir.h).
void SaveModel(const std::string& dir, const ModelConfig& config, const DepthNet& depth, const PoseNet& pose,
               files::Durability durability = files::Durability::kSync);

struct LoadedModel {
  ModelConfig config;
  DepthNet depth{nullptr};
  PoseNet pose{nullptr};
};
// Builds the nets from dir/config.json and loads dir/model.pt; throws std::runtime_error naming the file
// and the cause (missing file, bad JSON, missing or mis-shaped tensor). The nets are returned in eval mode.
LoadedModel LoadModel(const std::string& dir);

// Reads only dir/config.json's "model" entry.
ModelConfig LoadModelConfig(const std::string& dir);

// Throws std::runtime_error listing the differing fields, prefixed with `where`.
void CheckConfigMatches(const ModelConfig& expected, const ModelConfig& found, const std::string& where);

// Saves a torch archive to `path` (files::AtomicFile: temp name, fsync, rename) with every write checked: a full disk or an
// I/O error throws std::runtime_error naming the file and the OS cause instead of terminating the
// process (libtorch 1.13 finishes the zip in a destructor).
void SaveArchiveChecked(torch::serialize::OutputArchive& archive, const std::string& path,
                        files::Durability durability = files::Durability::kSync);

// dump(2) + "\n" through files::WriteFileAtomic (common/atomic_file.h: temp name, fsync, rename).
void WriteJsonAtomic(const std::string& path, const nlohmann::json& j,
                     files::Durability durability = files::Durability::kSync);

}  // namespace rdvo::model
