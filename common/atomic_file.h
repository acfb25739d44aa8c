// Crash-safe file output, used by every writer in rdvo (shards, manifests, checkpoints, poses, depth
// maps, reports). A file is written under a temporary name in its final directory and renamed over the
// final name only once every byte has been written and checked, so a reader sees either the old file or
// the complete new one, never a prefix. With Durability::kSync (the default) the data is also fsync'd
// before the rename and the directory after it, so the rename survives a power loss or a node crash,
// not only a killed process (POSIX rename alone orders nothing on disk).
//
// Every failure throws std::runtime_error naming the final path and the OS cause (strerror), and the
// temporary file is removed: nothing half-written stays on disk under any name.
//
// Temporary names: "<path>.tmp.<pid>", or with keep_extension "<dir>/.tmp.<pid>.<file name>" (for
// writers such as cv::imwrite that pick the encoder from the extension).
#pragma once

#include <cstddef>
#include <functional>
#include <string>
#include <string_view>

namespace rdvo::files {

enum class Durability {
  kSync,    // fsync the file before the rename and its directory after it (checkpoints, shards, manifests)
  kNoSync,  // rename only: safe against a killed process, not a power loss (per-frame inference outputs)
};

// The temporary name used for `path` (see above).
std::string TempPathFor(const std::string& path, bool keep_extension = false);

// Writes `bytes` to `path` atomically. The directory must exist.
void WriteFileAtomic(const std::string& path, std::string_view bytes, Durability durability = Durability::kSync);

// Streams a file into place. Write() throws on the first failed write; Commit() syncs (kSync), closes
// and renames; destroying an uncommitted AtomicFile (an exception unwinding) removes the temporary.
class AtomicFile {
 public:
  explicit AtomicFile(std::string path, Durability durability = Durability::kSync);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;

  void Write(const void* data, size_t size);
  void Commit();
  const std::string& path() const { return path_; }
  const std::string& temp_path() const { return temp_path_; }

 private:
  std::string path_;
  std::string temp_path_;
  Durability durability_;
  int fd_ = -1;
};

// For files that another library wrote to `temp_path` (HDF5, cv::imwrite): syncs it (kSync), renames it
// to `path` and syncs the directory. On failure removes `temp_path` and throws.
void CommitFile(const std::string& temp_path, const std::string& path, Durability durability = Durability::kSync);

// For libraries that write a file by name and report failure as `false` (cv::imwrite): calls
// write(temp) with TempPathFor(path, /*keep_extension=*/true); on false or an exception removes the
// temporary and throws "<path>: cannot write <what>"; then CommitFile.
void WriteViaTempFile(const std::string& path, const std::string& what,
                      const std::function<bool(const std::string& temp_path)>& write,
                      Durability durability = Durability::kSync);

// Renames a finished directory (every file in it already synced) to `path` and syncs the parent.
void CommitDirectory(const std::string& temp_dir, const std::string& path, Durability durability = Durability::kSync);

// fsync of a directory (makes renames and creations inside it durable). Throws naming the directory.
void SyncDirectory(const std::string& dir);
// fsync of an existing file (for data written with kNoSync that must become durable later).
void SyncFile(const std::string& path);

// Appends `line` + '\n' to `path` (created if missing) with one write(2) on an O_APPEND descriptor, so
// concurrent appenders never interleave within a line; every error throws naming the file. Not synced.
void AppendLine(const std::string& path, std::string_view line);

}  // namespace rdvo::files
