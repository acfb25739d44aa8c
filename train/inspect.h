// `rdvo inspect CKPT`: what a training/model checkpoint directory holds.
#pragma once

#include <string>

namespace rdvo::train {

// True when `dir` looks like a checkpoint (model.pt + config.json) or an out dir with `latest`.
bool IsCheckpoint(const std::string& dir);

// Prints the model and training config, step/epoch, parameter counts per net, the last metrics and
// a summary of the optimizer state; `json` prints one JSON object instead. Returns the exit code
// (0 ok, 1 with one clear message on stderr when the directory is not a readable checkpoint).
int InspectCheckpoint(const std::string& dir, bool json);

}  // namespace rdvo::train
