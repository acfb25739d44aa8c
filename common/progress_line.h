// Progress lines that never block the caller. The training loop prints one line per step on rank 0;
// under mpirun that stdout is a pseudo-terminal read by mpirun, whose buffer holds only a few KB. When
// mpirun stops reading (Open MPI 4.1, on SIGTERM, sleeps odls_base_sigkill_timeout seconds before it
// signals the ranks, reading nothing), a blocking printf stalls rank 0 inside a step, the other ranks
// wait in the next allreduce, and the job is SIGKILLed without its stop checkpoint (seen here). A line
// that cannot be written at once is dropped and counted instead; the next line that gets through says
// how many were dropped. metrics.jsonl keeps every step regardless.
//
// Regular files get plain (blocking) writes. A pipe, terminal or socket is written through its own
// non-blocking open file description (reopened via /proc/self/fd, so the O_NONBLOCK flag never leaks
// to the shell or other processes sharing the original one); where that fails, through poll(POLLOUT,
// 0) before each write.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

namespace rdvo::console {

class ProgressLineWriter {
 public:
  explicit ProgressLineWriter(int fd);  // fd stays owned by the caller
  ~ProgressLineWriter();
  ProgressLineWriter(const ProgressLineWriter&) = delete;
  ProgressLineWriter& operator=(const ProgressLineWriter&) = delete;

  // Writes `line` + '\n' whole, or drops it (returns false) when the reader is not keeping up.
  bool WriteLine(std::string_view line);
  int64_t dropped() const { return dropped_total_; }

 private:
  bool WriteAll(const std::string& bytes);
  int fd_;
  int own_fd_ = -1;  // the non-blocking reopened description, or -1
  bool regular_ = false;
  int64_t dropped_since_ = 0, dropped_total_ = 0;
};

// The process's stdout writer (created on first use; flushes stdio's stdout buffer before each line so
// the order with printf output is kept).
bool PrintProgressLine(std::string_view line);

}  // namespace rdvo::console
