// The on-disk protocol of training checkpoints, independent of what they contain. An output directory
// holds checkpoint directories `ckpt-<step, 8 digits>` and a file `latest` naming the newest one. A
// checkpoint directory is complete when it holds trainer_state.json (written last by the trainer).
//
// Crash safety (CommitCheckpoint): the contents go into a hidden `.ckpt-N.tmp`, which is renamed into
// place in one step; only then does `latest` (itself written via temp + rename) name it. A kill at any
// point leaves `latest` naming a complete checkpoint. Replacing a checkpoint of the same step moves the
// old one aside as `.ckpt-N.old` first, which ResolveCheckpoint still finds after a kill between the
// two renames. Errors remove the temp dir and throw naming the path and the cause; the previous
// checkpoints and `latest` are unchanged.
//
// Durability, two orders:
//  * kDurableFirst (periodic and final checkpoints): every file is fsync'd before the renames and each
//    directory after them, so `latest` never names a checkpoint a power loss could take back.
//  * kVisibleFirst (the stop-signal checkpoint): everything is written and renamed without waiting for
//    the disk, then flushed (each file, the checkpoint dir, `latest`, the out dir). A job manager gives
//    a stopped job a short grace period before SIGKILL (Open MPI's mpirun: odls_base_sigkill_timeout,
//    1 s by default), and one fsync on a busy disk or a network file system can take longer than that
//    (seen here: > 10 s after a build left GBs of dirty pages). A SIGKILL during the flush loses nothing
//    (the page cache holds the complete files); only a power loss or node crash within the flush could.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "common/atomic_file.h"

namespace rdvo::train {

enum class CheckpointOrder { kDurableFirst, kVisibleFirst };

// "ckpt-00000042".
std::string CheckpointName(int64_t step);

// The checkpoint `path` names: a checkpoint dir itself, or an out dir's `latest` (falling back to the
// newest complete checkpoint when `latest` names an incomplete one, with a warning). Throws otherwise.
std::string ResolveCheckpoint(const std::string& path);

// Removes the temp dirs of checkpoints a killed run did not finish (one training job per out dir).
void RemoveStaleCheckpointTemps(const std::string& out_dir);

// Retention: deletes the oldest complete `ckpt-N` dirs of `out_dir` until `keep` (>= 1) remain, never
// the one `latest` names, a temp dir being written, or anything else. A deleted dir is first renamed
// to a hidden `.ckpt-N.del` (removed by RemoveStaleCheckpointTemps after a kill), so no half-deleted
// checkpoint is ever visible under its name. Returns the names deleted, oldest first.
std::vector<std::string> PruneCheckpoints(const std::string& out_dir, int keep);

// Writes checkpoint `step` into `out_dir` (which must exist): `write(dir, durability)` fills the temp
// dir, writing each file with the given durability (files::AtomicFile), and must write what marks a
// complete checkpoint (trainer_state.json) last. Returns the final directory. See above for `order`.
std::string CommitCheckpoint(const std::string& out_dir, int64_t step, CheckpointOrder order,
                             const std::function<void(const std::string& dir, files::Durability)>& write);

}  // namespace rdvo::train
