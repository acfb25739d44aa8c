// Test-only fault-injection hooks, read from the environment (no effect unless the variables are set).
// They let the fault tests (tests/fault_test.cc, label `fault`) stop a real `rdvo` process at an exact
// point and kill it there, or poison one rank's loss, without timing races:
//
//   RDVO_TEST_PAUSE_AT=<point>[@<n>]  On the n-th arrival (default 1) at <point>, write
//                                    "<pid> <point>\n" to $RDVO_TEST_HOOK_MARKER (if set) and sleep
//                                    until killed (at most 300 s, then _exit(86), so a broken test
//                                    leaves no process behind). Points:
//                                      train-step:<k>  trainer, global step k, after backward and
//                                                      before the gradient allreduce
//                                      ckpt-write      trainer, inside SaveCheckpoint: model.pt and
//                                                      optimizer.pt are in the temp dir, the
//                                                      trainer_state.json and the rename are not done
//                                      ckpt-latest     trainer: the new ckpt dir is in place, `latest`
//                                                      is not yet updated
//                                      ckpt-flush      trainer, stop-signal checkpoint only: complete
//                                                      and named by `latest`, not yet fsync'd
//                                      stop-ckpt       trainer: the ranks agreed to stop, the
//                                                      stop-signal checkpoint is not begun (a
//                                                      checkpoint too slow for the launcher's grace)
//                                      shard-write     preprocess: one drive is in the shard's temp
//                                                      file, the shard is not finished/renamed
//   RDVO_TEST_SIGNAL_AT=<point>      On arrival at <point>, raise(SIGUSR1) in this process: a stop
//                                    signal that reaches one rank at an exact point. Points:
//                                      after-sync:<k>  trainer, global step k, just after the
//                                                      allreduce that agrees on stopping
//   RDVO_TEST_MARK_AT=<point>        On arrival at <point>, write "<pid> <point>\n" to
//                                    $RDVO_TEST_MARK_FILE and go on: an event a test can wait for
//                                    instead of sleeping. Only rank $RDVO_TEST_MARK_RANK (default 0).
//                                    Points:
//                                      pre-sync:<k>    trainer, global step k, just before the
//                                                      gradient allreduce
//   RDVO_TEST_HOOK_RANK=<r>          Only the MPI rank r takes the pause, signal and NaN hooks (default:
//                                    every rank).
//   RDVO_TEST_NAN_AT_STEP=<k>        Trainer: the loss of global step k becomes NaN on the hooked rank
//                                    (RDVO_TEST_NAN_WHERE=input poisons the input images instead, so
//                                    the forward pass and batch-norm statistics see the NaN too).
#pragma once

#include <unistd.h>

#include <chrono>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <thread>

namespace rdvo::fault {

// The MPI rank of this process from the launcher's environment (0 when not launched by MPI).
inline int EnvRank() {
  for (const char* v : {"OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK", "SLURM_PROCID"})
    if (const char* s = std::getenv(v)) return std::atoi(s);
  return 0;
}

// True when the hooks apply to `rank` (-1 = take it from the environment).
inline bool HookedRank(int rank = -1) {
  const char* r = std::getenv("RDVO_TEST_HOOK_RANK");
  if (!r || !*r) return true;
  return std::atoi(r) == (rank < 0 ? EnvRank() : rank);
}

// Writes "<pid> <point>\n" to `path` via a temp file + rename (a reader never sees half a line).
inline void WriteMarker(const char* path, const std::string& point) {
  const std::string tmp = std::string(path) + ".tmp";
  if (FILE* f = std::fopen(tmp.c_str(), "w")) {
    std::fprintf(f, "%d %s\n", static_cast<int>(getpid()), point.c_str());
    std::fclose(f);
    std::rename(tmp.c_str(), path);
  }
}

// See the file comment. Cheap when RDVO_TEST_PAUSE_AT is unset (one getenv).
inline void PausePoint(const std::string& point, int rank = -1) {
  const char* spec = std::getenv("RDVO_TEST_PAUSE_AT");
  if (!spec || !*spec) return;
  std::string want = spec;
  int nth = 1;
  if (const auto at = want.rfind('@'); at != std::string::npos) {
    nth = std::atoi(want.c_str() + at + 1);
    want.resize(at);
  }
  if (want != point || !HookedRank(rank)) return;
  static thread_local std::string last_point;
  static thread_local int arrivals = 0;
  if (last_point != point) {
    last_point = point;
    arrivals = 0;
  }
  if (++arrivals != nth) return;
  if (const char* marker = std::getenv("RDVO_TEST_HOOK_MARKER")) WriteMarker(marker, point);
  std::fprintf(stderr, "rdvo test hook: pid %d paused at %s (RDVO_TEST_PAUSE_AT)\n", static_cast<int>(getpid()),
               point.c_str());
  std::fflush(stderr);
  for (int i = 0; i < 3000; ++i) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  _exit(86);
}

// See the file comment (RDVO_TEST_MARK_AT). Cheap when unset.
inline void MarkPoint(const std::string& point, int rank) {
  const char* spec = std::getenv("RDVO_TEST_MARK_AT");
  if (!spec || point != spec) return;
  const char* r = std::getenv("RDVO_TEST_MARK_RANK");
  if (rank != ((r && *r) ? std::atoi(r) : 0)) return;
  if (const char* path = std::getenv("RDVO_TEST_MARK_FILE")) WriteMarker(path, point);
}

// See the file comment (RDVO_TEST_SIGNAL_AT). Cheap when unset.
inline void SignalPoint(const std::string& point, int rank = -1) {
  const char* spec = std::getenv("RDVO_TEST_SIGNAL_AT");
  if (!spec || point != spec || !HookedRank(rank)) return;
  std::raise(SIGUSR1);
}

// True when the trainer should poison global step `step` on `rank` (RDVO_TEST_NAN_AT_STEP).
inline bool InjectNanAt(int64_t step, int rank) {
  const char* s = std::getenv("RDVO_TEST_NAN_AT_STEP");
  if (!s || !*s) return false;
  return std::strtoll(s, nullptr, 10) == step && HookedRank(rank);
}

// "loss" (default) or "input" (RDVO_TEST_NAN_WHERE).
inline std::string NanWhere() {
  const char* s = std::getenv("RDVO_TEST_NAN_WHERE");
  return s && *s ? std::string(s) : std::string("loss");
}

}  // namespace rdvo::fault
