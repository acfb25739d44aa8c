// Fallback when pipeline/ is not built: OpenShardSource reports it.
#ifndef RDVO_HAVE_PIPELINE
#include <stdexcept>

#include "train/shard_source.h"

namespace rdvo::train {

std::shared_ptr<const WindowSource> OpenShardSource(const std::string& manifest_or_dir, int, int) {
  throw std::runtime_error("cannot read " + manifest_or_dir +
                           ": this rdvo was built without pipeline/ (rdvo_pipeline), so shards cannot be read");
}

}  // namespace rdvo::train
#endif
