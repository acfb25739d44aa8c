// How rdvo opens and creates HDF5 files: one file-access property list (fapl) per purpose, used by every
// H5Fopen / H5Fcreate in the tree (shards, their tests), so that shards work on parallel file systems.
//
// File locks. HDF5 >= 1.10 flock()s every file it opens (shared to read, exclusive to write) and fails
// the open with "unable to lock file" where the file system refuses the lock: NFS without lockd (ENOLCK),
// Cray DVS (ENOTSUP), Lustre mounted without flock (ENOSYS; Debian's HDF5 is built "best-effort" and
// skips that one by default, other builds do not). rdvo's rule:
//  - Readers (kRead): no lock at all. A shard is immutable once it has its final name (ShardWriter writes
//    a private temporary name and renames it into place only when complete), so a reader has no writer
//    to exclude; rdvo train/infer/inspect/eval read shards on any file system.
//  - Writers (kWrite): HDF5's lock in best-effort mode, whatever the library's build default: taken where
//    the file system has locks (another HDF5 program cannot open the shard being written), skipped where
//    flock() reports ENOSYS (not implemented). Any other refusal fails the create with an error that says
//    so and names the switch below; writing without the lock is safe for rdvo (the temporary name is the
//    writer's alone), it only loses that guard against other programs.
//  - HDF5_USE_FILE_LOCKING, when set in the environment (FALSE or 0: no locks; TRUE or 1: locks, every
//    failure an error; BEST_EFFORT), overrides both: HDF5 gives it precedence over any fapl and reads it
//    once, when the library initialises. A job that writes shards on a file system without locks sets
//    HDF5_USE_FILE_LOCKING=FALSE; one that only reads them needs nothing.
// HDF5 older than 1.10.7 (and 1.12.0) has no per-fapl switch: there only the environment variable works.
//
// Every HDF5 call goes through preprocess::Hdf5Mutex() (shard.h); call these with it held.
#pragma once

#include <hdf5.h>

#include <string>

namespace rdvo::preprocess {

enum class Hdf5Access {
  kRead,   // H5Fopen(..., H5F_ACC_RDONLY, fapl): no file lock
  kWrite,  // H5Fcreate / H5Fopen(..., H5F_ACC_RDWR, fapl): best-effort file lock
};

// A new file-access property list for `access` (the caller closes it, H5Pclose); throws naming `file` if
// HDF5 refuses to make one.
hid_t Hdf5FileAccess(Hdf5Access access, const std::string& file);

// The operating-system cause HDF5 recorded on its error stack (its sec2 driver logs "errno = 28, error
// message = 'No space left on device'"), as " (No space left on device)", or "" when there is none.
std::string Hdf5OsCause();

// Why the H5Fopen / H5Fcreate that just failed failed, from HDF5's error stack: when the file system
// refused HDF5's file lock, `what` and a sentence saying so and what to set; otherwise `what`, then
// `usual_cause` (e.g. " (truncated or corrupt shard)"), then the OS cause.
std::string Hdf5OpenFailure(const std::string& what, const std::string& usual_cause = "");

}  // namespace rdvo::preprocess
