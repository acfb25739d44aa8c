#include "common/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <utility>

namespace rdvo::files {
namespace {

namespace fs = std::filesystem;

[[noreturn]] void Fail(const std::string& path, const std::string& what, int err) {
  throw std::runtime_error(path + ": " + what + ": " + std::strerror(err ? err : EIO));
}

void RemoveQuietly(const std::string& p) {
  std::error_code ec;
  fs::remove(p, ec);  // best effort while already failing: the original error is the one reported
}

std::string ParentDir(const std::string& path) {
  const fs::path parent = fs::path(path).parent_path();
  return parent.empty() ? std::string(".") : parent.string();
}

void FsyncPath(const std::string& p, const std::string& report_as) {
  const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) Fail(report_as, "cannot open " + p + " to sync it", errno);
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) Fail(report_as, "fsync of " + p + " failed", err);
}

void Rename(const std::string& from, const std::string& to) {
  if (std::rename(from.c_str(), to.c_str()) != 0) Fail(to, "cannot rename " + from + " into place", errno);
}

}  // namespace

std::string TempPathFor(const std::string& path, bool keep_extension) {
  const std::string pid = std::to_string(::getpid());
  if (!keep_extension) return path + ".tmp." + pid;
  const fs::path p(path);
  return (p.parent_path() / (".tmp." + pid + "." + p.filename().string())).string();
}

void SyncDirectory(const std::string& dir) { FsyncPath(dir, dir); }
void SyncFile(const std::string& path) { FsyncPath(path, path); }

AtomicFile::AtomicFile(std::string path, Durability durability)
    : path_(std::move(path)), temp_path_(TempPathFor(path_)), durability_(durability) {
  const std::string dir = ParentDir(path_);
  if (!fs::is_directory(dir)) throw std::runtime_error(path_ + ": output folder " + dir + " does not exist");
  fd_ = ::open(temp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) Fail(path_, "cannot create " + temp_path_, errno);
}

AtomicFile::~AtomicFile() {
  if (fd_ >= 0) {
    ::close(fd_);
    RemoveQuietly(temp_path_);
  }
}

void AtomicFile::Write(const void* data, size_t size) {
  if (fd_ < 0) throw std::logic_error(path_ + ": AtomicFile::Write after Commit");
  const char* p = static_cast<const char*>(data);
  while (size > 0) {
    const ssize_t n = ::write(fd_, p, size);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) Fail(path_, "write failed", n < 0 ? errno : ENOSPC);
    p += n;
    size -= static_cast<size_t>(n);
  }
}

void AtomicFile::Commit() {
  if (fd_ < 0) throw std::logic_error(path_ + ": AtomicFile::Commit called twice");
  if (durability_ == Durability::kSync && ::fsync(fd_) != 0) Fail(path_, "fsync failed", errno);
  const int fd = std::exchange(fd_, -1);
  if (::close(fd) != 0) {  // NFS and some FUSE file systems report write errors only here
    const int err = errno;
    RemoveQuietly(temp_path_);
    Fail(path_, "close failed", err);
  }
  try {
    Rename(temp_path_, path_);
    if (durability_ == Durability::kSync) SyncDirectory(ParentDir(path_));
  } catch (...) {
    RemoveQuietly(temp_path_);
    throw;
  }
}

void WriteFileAtomic(const std::string& path, std::string_view bytes, Durability durability) {
  AtomicFile file(path, durability);
  file.Write(bytes.data(), bytes.size());
  file.Commit();
}

void CommitFile(const std::string& temp_path, const std::string& path, Durability durability) {
  try {
    if (durability == Durability::kSync) FsyncPath(temp_path, path);
    Rename(temp_path, path);
    if (durability == Durability::kSync) SyncDirectory(ParentDir(path));
  } catch (...) {
    RemoveQuietly(temp_path);
    throw;
  }
}

void WriteViaTempFile(const std::string& path, const std::string& what,
                      const std::function<bool(const std::string& temp_path)>& write, Durability durability) {
  const std::string temp = TempPathFor(path, /*keep_extension=*/true);
  bool ok = false;
  try {
    ok = write(temp);
  } catch (...) {
    RemoveQuietly(temp);
    throw;
  }
  if (!ok) {
    RemoveQuietly(temp);
    throw std::runtime_error(path + ": cannot write " + what);
  }
  CommitFile(temp, path, durability);
}

void CommitDirectory(const std::string& temp_dir, const std::string& path, Durability durability) {
  if (durability == Durability::kSync) FsyncPath(temp_dir, path);  // the entries created inside it
  Rename(temp_dir, path);
  if (durability == Durability::kSync) SyncDirectory(ParentDir(path));
}

void AppendLine(const std::string& path, std::string_view line) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) Fail(path, "cannot open for appending", errno);
  std::string buf(line);
  buf.push_back('\n');
  const off_t before = ::lseek(fd, 0, SEEK_END);
  ssize_t n;
  do {
    n = ::write(fd, buf.data(), buf.size());
  } while (n < 0 && errno == EINTR);
  const int err = errno;
  // A cut-short line would make the file unparsable as JSON lines: take it back.
  if (n >= 0 && static_cast<size_t>(n) != buf.size() && before >= 0 && ::ftruncate(fd, before) != 0) {
    // nothing more to do: the error below is reported either way
  }
  const bool closed = ::close(fd) == 0;
  if (n < 0) Fail(path, "append failed", err);
  if (static_cast<size_t>(n) != buf.size()) Fail(path, "append was cut short (disk full?)", ENOSPC);
  if (!closed) Fail(path, "close failed", errno);
}

}  // namespace rdvo::files
