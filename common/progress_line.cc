#include "common/progress_line.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>

namespace rdvo::console {

ProgressLineWriter::ProgressLineWriter(int fd) : fd_(fd) {
  struct stat st {};
  if (::fstat(fd, &st) == 0 && S_ISREG(st.st_mode)) {
    regular_ = true;
    return;
  }
  const std::string self = "/proc/self/fd/" + std::to_string(fd);
  own_fd_ = ::open(self.c_str(), O_WRONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
}

ProgressLineWriter::~ProgressLineWriter() {
  if (own_fd_ >= 0) ::close(own_fd_);
}

bool ProgressLineWriter::WriteAll(const std::string& bytes) {
  const int fd = own_fd_ >= 0 ? own_fd_ : fd_;
  if (!regular_ && own_fd_ < 0) {
    pollfd p{fd, POLLOUT, 0};
    if (::poll(&p, 1, 0) != 1 || !(p.revents & POLLOUT)) return false;
  }
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n > 0) {
      done += static_cast<size_t>(n);
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    // EAGAIN (full) or an error. A line cut short (a terminal that took part of it) is ended, so the
    // next one starts on its own line; not counted as dropped.
    if (done > 0) {
      const char nl = '\n';
      (void)!::write(fd, &nl, 1);
      return true;
    }
    return false;
  }
  return true;
}

bool ProgressLineWriter::WriteLine(std::string_view line) {
  std::string bytes;
  if (dropped_since_ > 0)
    bytes = "(" + std::to_string(dropped_since_) +
            " progress line(s) not shown: the output was not being read; metrics.jsonl has every step)\n";
  bytes.append(line);
  bytes.push_back('\n');
  if (WriteAll(bytes)) {
    dropped_since_ = 0;
    return true;
  }
  ++dropped_since_;
  ++dropped_total_;
  return false;
}

bool PrintProgressLine(std::string_view line) {
  static ProgressLineWriter writer(STDOUT_FILENO);
  std::fflush(stdout);
  return writer.WriteLine(line);
}

}  // namespace rdvo::console
