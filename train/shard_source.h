// Training windows from preprocessed HDF5 shards (pipeline::ShardDataset), as a WindowSource.
#pragma once

#include <memory>
#include <string>

#include "train/trainer.h"

namespace rdvo::train {

// manifest_or_dir: a manifest.json or its folder. Checks that the frames are height x width.
// Throws std::runtime_error naming the path when it cannot be read, and when the pipeline library is
// not part of this build.
std::shared_ptr<const WindowSource> OpenShardSource(const std::string& manifest_or_dir, int height, int width);

}  // namespace rdvo::train
