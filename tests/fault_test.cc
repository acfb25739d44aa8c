// Fault tests (ctest label `fault`): the real `rdvo` binary under mpirun -np 2 on a tiny synthetic data
// set, killed or starved at exact points (test hooks of common/fault_hooks.h), and what must hold after.
//  * KillOneRank: kill -9 of rank 1 while rank 0 waits in the gradient allreduce ends the job within
//    seconds (mpirun's own abort); the last checkpoint loads; --resume ends bit-identical to a straight run.
//  * HungRankWatchdog: a rank that stops (alive, never reaching the allreduce) ends the job after
//    --collective-timeout.
//  * SigtermToMpirun: SIGTERM to mpirun (with OMPI_MCA_odls_base_sigkill_timeout=10) -> agreed checkpoint,
//    ranks exit 0, metrics.jsonl records the stop; resume is exact.
//  * CtrlCWithDefaultOpenMpiSettings: SIGINT to mpirun's process group, no MCA settings -> mpirun's
//    SIGTERM reaches the ranks, which checkpoint within its 1 s grace; resume is exact.
//  * SigtermToMpirunWithAStopCheckpointTooSlowForTheGrace: the stop checkpoint hangs, mpirun SIGKILLs
//    the ranks: the last periodic --ckpt-minutes checkpoint survives and resumes exactly.
//  * SigtermToOneRank: SIGTERM to one rank's pid -> both ranks stop together, exit 0; resume is exact.
//  * StopCheckpointKilledInFlush: SIGUSR1 (forwarded by mpirun to the ranks) -> the stop-signal
//    checkpoint; rank 0 is killed after it is complete and named by `latest` but before any fsync
//    (train/checkpoint_dir.h, kVisibleFirst): it loads and resume is exact.
//  * CheckpointWriteInterrupted: kill -9 inside SaveCheckpoint (before the rename / before `latest`):
//    `latest` names a complete checkpoint that loads; resume from the out dir is exact.
//  * PreprocessKilledMidShard: no partial shard under its final name; the rerun reuses the complete
//    shard and the result equals a straight run byte for byte.
//  * UnwritableOutput / DiskFull*: one error naming the path and the cause, exit != 0, no corrupt files.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "common/atomic_file.h"
#include "model/checkpoint.h"
#include "tests/test_util.h"
#include "train/trainer.h"

namespace rdvo {
namespace {

namespace fs = std::filesystem;
using testing::RdvoBin;
using testing::RunCommand;
using testing::TempDir;
using Clock = std::chrono::steady_clock;

double Since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

std::string Q(const fs::path& p) { return "'" + p.string() + "'"; }

std::string ReadText(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Environment every mpirun needs here (root in containers, one thread per rank).
const char* kMpiEnv = "OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMP_NUM_THREADS=1 ";

// A command started in the background in its own process group (so cleanup can kill mpirun and its
// ranks together), output to a log file.
class Background {
 public:
  Background(const std::string& cmd, const fs::path& log) : log_(log) {
    pid_ = fork();
    if (pid_ == 0) {
      setpgid(0, 0);
      const std::string full = "exec env " + cmd + " > " + Q(log) + " 2>&1";
      execl("/bin/sh", "sh", "-c", full.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    setpgid(pid_, pid_);
  }
  ~Background() {
    if (!done_) {
      kill(-pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  pid_t pid() const { return pid_; }
  // Waits up to `seconds` (times RDVO_TEST_TIMEOUT_SCALE); returns the exit code (128 + signal), or -1
  // on timeout.
  int Wait(double seconds) {
    seconds *= testing::TimeoutScale();
    const auto t0 = Clock::now();
    while (!done_) {
      int status = 0;
      const pid_t r = waitpid(pid_, &status, WNOHANG);
      if (r == pid_) {
        done_ = true;
        code_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
        break;
      }
      if (Since(t0) > seconds) return -1;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return code_;
  }
  std::string Log() const { return ReadText(log_); }

 private:
  fs::path log_;
  pid_t pid_ = -1;
  bool done_ = false;
  int code_ = -1;
};

// Polls until `pred` holds or `seconds` (times RDVO_TEST_TIMEOUT_SCALE) pass.
template <typename F>
bool WaitFor(F pred, double seconds) {
  seconds *= testing::TimeoutScale();
  const auto t0 = Clock::now();
  while (!pred()) {
    if (Since(t0) > seconds) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return true;
}

// The pid written by a paused process into the hook marker file.
pid_t MarkerPid(const fs::path& marker) {
  std::ifstream in(marker);
  long pid = -1;
  in >> pid;
  return static_cast<pid_t>(pid);
}

// Synthetic KITTI-odometry scene -> shards (2 sequences x 24 frames at 32x104, 3-frame windows: 44
// windows, 22 steps per epoch on 2 ranks).
class FaultTest : public ::testing::Test {
 protected:
  void SetUp() override {
    RDVO_REQUIRE_PREREQUISITE(fs::exists(RdvoBin()), "the rdvo binary at " + RdvoBin());
    const auto made = testing::MakeTinySynthShards(tmp_.path(), data());
    ASSERT_EQ(made.exit_code, 0) << made.output;
  }
  fs::path data() const { return tmp_ / "shards"; }

  // `rdvo train` under mpirun -np 2 (tiny config, 1 thread per rank).
  std::string TrainCmd(const fs::path& out, int64_t max_steps, const std::string& extra = "",
                       const std::string& env = "") const {
    return std::string(kMpiEnv) + env + " mpirun -np 2 --oversubscribe --bind-to none -x OMP_NUM_THREADS " +
           "-x RDVO_TEST_PAUSE_AT -x RDVO_TEST_HOOK_RANK -x RDVO_TEST_HOOK_MARKER -x RDVO_TEST_NAN_AT_STEP " +
           "-x RDVO_TEST_MARK_AT -x RDVO_TEST_MARK_RANK -x RDVO_TEST_MARK_FILE " +
           RdvoBin() + " train --data " + Q(data()) + " --out " + Q(out) +
           " --config tiny --threads 1 --epochs 100 --seed 5 --lr 1e-3 --max_steps " + std::to_string(max_steps) +
           " " + extra;
  }
  // An uninterrupted run of `steps` steps; returns its final checkpoint.
  fs::path Reference(int64_t steps) {
    const fs::path out = tmp_ / ("ref-" + std::to_string(steps));
    const auto r = RunCommand(TrainCmd(out, steps));
    EXPECT_EQ(r.exit_code, 0) << r.output;
    return train::ResolveCheckpoint(out.string());
  }

  TempDir tmp_{"rdvo-fault"};
};

// Every parameter and buffer of two checkpoints, bit for bit.
void ExpectSameWeights(const fs::path& a, const fs::path& b) {
  auto ma = model::LoadModel(a.string());
  auto mb = model::LoadModel(b.string());
  int64_t compared = 0;
  for (const auto& [na, nb] : std::vector<std::pair<torch::nn::Module*, torch::nn::Module*>>{{ma.depth.get(), mb.depth.get()},
                               {ma.pose.get(), mb.pose.get()}}) {
    const auto pa = na->named_parameters(true), pb = nb->named_parameters(true);
    ASSERT_EQ(pa.size(), pb.size());
    for (const auto& item : pa) {
      const auto& other = pb[item.key()];
      EXPECT_TRUE(torch::equal(item.value(), other))
          << item.key() << " differs by " << (item.value() - other).abs().max().item<double>() << " between " << a
          << " and " << b;
      ++compared;
    }
    for (const auto& item : na->named_buffers(true))
      EXPECT_TRUE(torch::equal(item.value(), nb->named_buffers(true)[item.key()])) << item.key();
  }
  EXPECT_GT(compared, 10);
}

// Lines in a run's metrics.jsonl so far (0 before it exists).
int64_t MetricsLines(const fs::path& out) {
  const std::string m = ReadText(out / "metrics.jsonl");
  return std::count(m.begin(), m.end(), '\n');
}

int64_t StepOf(const fs::path& ckpt) {
  return nlohmann::json::parse(ReadText(ckpt / "trainer_state.json")).at("global_step").get<int64_t>();
}

std::vector<std::string> List(const fs::path& dir) {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(dir, ec)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

std::string Join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += x + " ";
  return s;
}

TEST_F(FaultTest, KillOneRank) {
  const fs::path out = tmp_ / "run", marker = tmp_ / "marker", entered = tmp_ / "rank0-pre-sync";
  // Rank 1 stops after the backward of step 5, before the allreduce; rank 0 blocks in that allreduce
  // (it marks the moment it enters it: RDVO_TEST_MARK_AT). The watchdog is off
  // (--collective-timeout 0): ending the job is mpirun's own doing.
  Background job(TrainCmd(out, 6, "--ckpt_every 2 --collective_timeout 0",
                          "RDVO_TEST_PAUSE_AT=train-step:5 RDVO_TEST_HOOK_RANK=1 RDVO_TEST_HOOK_MARKER=" + Q(marker) +
                              " RDVO_TEST_MARK_AT=pre-sync:5 RDVO_TEST_MARK_RANK=0 RDVO_TEST_MARK_FILE=" + Q(entered)),
                 tmp_ / "job.log");
  ASSERT_TRUE(WaitFor([&] { return fs::exists(marker) && fs::exists(entered); }, 90)) << job.Log();
  const auto t0 = Clock::now();
  ASSERT_EQ(kill(MarkerPid(marker), SIGKILL), 0);
  const int code = job.Wait(30);
  const double seconds = Since(t0);
  ASSERT_NE(code, -1) << "the job still runs 30 s after kill -9 of one rank\n" << job.Log();
  std::printf("kill -9 of rank 1: mpirun exited with %d after %.2f s\n", code, seconds);
  EXPECT_NE(code, 0) << job.Log();
  EXPECT_LT(seconds, 10.0 * testing::TimeoutScale());
  // The last complete checkpoint is step 4, named by `latest`, and it loads.
  EXPECT_EQ(ReadText(out / "latest"), "ckpt-00000004\n");
  const fs::path last = train::ResolveCheckpoint(out.string());
  EXPECT_EQ(StepOf(last), 4);
  EXPECT_NO_THROW(model::LoadModel(last.string()));
  EXPECT_FALSE(fs::exists(out / "ckpt-00000006"));
  // Resume finishes the 6 steps, bit-identical to a straight 6-step run.
  const auto r = RunCommand(TrainCmd(out, 6, "--ckpt_every 2 --resume " + Q(out)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const fs::path resumed = train::ResolveCheckpoint(out.string());
  EXPECT_EQ(StepOf(resumed), 6);
  ExpectSameWeights(resumed, Reference(6));
}

TEST_F(FaultTest, HungRankWatchdog) {
  const fs::path out = tmp_ / "run", marker = tmp_ / "marker";
  Background job(TrainCmd(out, 6, "--collective_timeout 3",
                          "RDVO_TEST_PAUSE_AT=train-step:2 RDVO_TEST_HOOK_RANK=1 RDVO_TEST_HOOK_MARKER=" + Q(marker)),
                 tmp_ / "job.log");
  ASSERT_TRUE(WaitFor([&] { return fs::exists(marker); }, 90)) << job.Log();
  const auto t0 = Clock::now();
  const int code = job.Wait(40);
  const double seconds = Since(t0);
  ASSERT_NE(code, -1) << "a hung rank kept the job alive for 40 s despite --collective-timeout 3\n" << job.Log();
  std::printf("hung rank 1: mpirun exited with %d %.2f s after the rank stopped\n", code, seconds);
  EXPECT_NE(code, 0);
  EXPECT_LT(seconds, 20.0 * testing::TimeoutScale());
  EXPECT_NE(job.Log().find("rank 0 blocked in MPI_Allreduce for more than 3 s"), std::string::npos) << job.Log();
}

// Open MPI 4.1's mpirun, on SIGTERM, waits odls_base_sigkill_timeout s (default 1), sends the ranks
// SIGTERM, waits as long again, then SIGKILLs them: with the default, a step + checkpoint longer than
// ~1 s (the ASan build, any real config) is killed. The test runs what README tells users to set.
TEST_F(FaultTest, SigtermToMpirun) {
  const fs::path out = tmp_ / "run";
  Background job(TrainCmd(out, 500, "", "OMPI_MCA_odls_base_sigkill_timeout=10 "), tmp_ / "job.log");
  ASSERT_TRUE(WaitFor([&] { return MetricsLines(out) >= 2; }, 90)) << job.Log();
  ASSERT_EQ(kill(job.pid(), SIGTERM), 0);
  const int code = job.Wait(60);
  ASSERT_NE(code, -1) << job.Log();
  // Open MPI's mpirun reports 1 when it was told to terminate, even though every rank exited 0 after
  // the checkpoint. What the ranks print now need not reach the log (mpirun's main thread sleeps
  // through its kill sequence instead of reading their output), so the record is metrics.jsonl's.
  const std::string log = job.Log();
  std::printf("SIGTERM to mpirun: exit %d; the ranks' last line %s forwarded\n", code,
              log.find("rdvo train: stopped by signal at step") == std::string::npos ? "was not" : "was");
  EXPECT_EQ(log.find("rank 1):"), std::string::npos) << log;  // no error from any rank
  EXPECT_EQ(log.find("rank 0):"), std::string::npos) << log;
  const fs::path ckpt = train::ResolveCheckpoint(out.string());
  const int64_t step = StepOf(ckpt);
  EXPECT_GE(step, 2);
  EXPECT_LT(step, 500);
  const nlohmann::json last = testing::LastJsonLine(out / "metrics.jsonl");
  EXPECT_EQ(last.value("event", ""), "stopped") << last;
  EXPECT_EQ(last.value("signal", ""), "SIGTERM") << last;
  EXPECT_EQ(last.value("step", -1), step) << last;
  EXPECT_EQ(fs::path(last.value("checkpoint", "")), ckpt) << last;
  ASSERT_NO_THROW(model::LoadModel(ckpt.string()));
  const auto r = RunCommand(TrainCmd(out, step + 2, "--resume " + Q(out)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameWeights(train::ResolveCheckpoint(out.string()), Reference(step + 2));
}

// The ranks' pids: mpirun's child processes (Open MPI starts local ranks directly, each in its own
// process group).
std::vector<pid_t> ChildPids(pid_t parent) {
  std::vector<pid_t> pids;
  for (const auto& e : fs::directory_iterator("/proc")) {
    const std::string name = e.path().filename().string();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream in(e.path() / "stat");
    std::string stat;
    std::getline(in, stat);
    const size_t close = stat.rfind(')');  // "pid (comm) state ppid ..."; comm may hold spaces
    if (close == std::string::npos) continue;
    std::istringstream rest(stat.substr(close + 1));
    std::string state;
    long ppid = -1;
    rest >> state >> ppid;
    if (ppid == parent) pids.push_back(static_cast<pid_t>(std::stol(name)));
  }
  return pids;
}

// Ctrl-C in the terminal that runs `mpirun … rdvo train` with no MCA settings: SIGINT reaches the
// foreground process group, which holds mpirun only (Open MPI puts each rank in a process group of its
// own). mpirun then SIGTERMs the ranks and SIGKILLs them 1 s later; a tiny-config step and its stop
// checkpoint fit in that grace, so the run stops with a checkpoint and resumes exactly. (A real config
// needs more than 1 s: then the last periodic --ckpt-minutes checkpoint is what survives, README.)
TEST_F(FaultTest, CtrlCWithDefaultOpenMpiSettings) {
  const fs::path out = tmp_ / "run";
  Background job(TrainCmd(out, 500), tmp_ / "job.log");
  ASSERT_TRUE(WaitFor([&] { return MetricsLines(out) >= 2; }, 90)) << job.Log();
  const int64_t seen = MetricsLines(out);
  ASSERT_EQ(kill(-job.pid(), SIGINT), 0);  // the whole foreground process group, as the terminal does
  ASSERT_NE(job.Wait(60), -1) << job.Log();
  const fs::path ckpt = train::ResolveCheckpoint(out.string());
  const int64_t step = StepOf(ckpt);
  EXPECT_GE(step, seen);
  EXPECT_LT(step, 500);
  const nlohmann::json last = testing::LastJsonLine(out / "metrics.jsonl");
  EXPECT_EQ(last.value("event", ""), "stopped") << last << "\n" << job.Log();
  EXPECT_EQ(last.value("signal", ""), "SIGTERM") << last;  // what mpirun sends the ranks on SIGINT
  EXPECT_EQ(last.value("step", -1), step) << last;
  const auto r = RunCommand(TrainCmd(out, step + 2, "--resume " + Q(out)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameWeights(train::ResolveCheckpoint(out.string()), Reference(step + 2));
}

// The guarantee for configs whose stop checkpoint cannot fit Open MPI's 1 s grace: SIGTERM to mpirun
// with no MCA settings while the stop checkpoint hangs (RDVO_TEST_PAUSE_AT=stop-ckpt on rank 0) gets the
// ranks SIGKILLed, and the newest periodic --ckpt-minutes checkpoint survives: `latest` names the last
// one metrics.jsonl recorded, no stop record exists, and resume is exact.
TEST_F(FaultTest, SigtermToMpirunWithAStopCheckpointTooSlowForTheGrace) {
  const fs::path out = tmp_ / "run", marker = tmp_ / "marker";
  Background job(TrainCmd(out, 500, "--ckpt-minutes 0.005",  // every 0.3 s: every few tiny steps
                          "RDVO_TEST_PAUSE_AT=stop-ckpt RDVO_TEST_HOOK_RANK=0 RDVO_TEST_HOOK_MARKER=" + Q(marker)),
                 tmp_ / "job.log");
  ASSERT_TRUE(WaitFor([&] { return ReadText(out / "metrics.jsonl").find("\"ckpt_minutes\"") != std::string::npos; }, 90))
      << job.Log();
  ASSERT_EQ(kill(job.pid(), SIGTERM), 0);
  ASSERT_TRUE(WaitFor([&] { return fs::exists(marker); }, 60)) << job.Log();
  const int code = job.Wait(60);
  ASSERT_NE(code, -1) << job.Log();
  EXPECT_NE(code, 0);  // the ranks were SIGKILLed
  int64_t last_periodic = -1;
  for (const auto& j : testing::JsonLines(out / "metrics.jsonl")) {
    EXPECT_NE(j.value("event", ""), "stopped") << j;
    if (j.value("event", "") == "checkpoint") last_periodic = j.at("step").get<int64_t>();
  }
  ASSERT_GE(last_periodic, 1);
  const fs::path ckpt = train::ResolveCheckpoint(out.string());
  EXPECT_EQ(StepOf(ckpt), last_periodic);
  const auto r = RunCommand(TrainCmd(out, last_periodic + 2, "--resume " + Q(out)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameWeights(train::ResolveCheckpoint(out.string()), Reference(last_periodic + 2));
}

// SIGTERM to one rank only (what a job manager that signals the processes does, or a user's kill of
// one pid): both ranks agree on the stop, checkpoint and exit 0, so mpirun exits 0 too. The start of
// the run says where checkpoints go and how to stop.
TEST_F(FaultTest, SigtermToOneRank) {
  const fs::path out = tmp_ / "run";
  Background job(TrainCmd(out, 500), tmp_ / "job.log");
  ASSERT_TRUE(WaitFor([&] { return MetricsLines(out) >= 2; }, 90)) << job.Log();
  const auto ranks = ChildPids(job.pid());
  ASSERT_EQ(ranks.size(), 2u) << "mpirun's children: " << ranks.size();
  ASSERT_EQ(kill(ranks[1], SIGTERM), 0);
  const int code = job.Wait(60);
  ASSERT_NE(code, -1) << job.Log();
  EXPECT_EQ(code, 0) << job.Log();
  const std::string log = job.Log();
  EXPECT_NE(log.find("rdvo train: checkpoints go to " + out.string()), std::string::npos) << log;
  EXPECT_NE(log.find("every 10 min"), std::string::npos) << log;  // the default --ckpt-minutes
  const fs::path ckpt = train::ResolveCheckpoint(out.string());
  const nlohmann::json last = testing::LastJsonLine(out / "metrics.jsonl");
  EXPECT_EQ(last.value("event", ""), "stopped") << last;
  EXPECT_EQ(last.value("step", -1), StepOf(ckpt)) << last;
  const auto r = RunCommand(TrainCmd(out, StepOf(ckpt) + 2, "--resume " + Q(out)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameWeights(train::ResolveCheckpoint(out.string()), Reference(StepOf(ckpt) + 2));
}

TEST_F(FaultTest, StopCheckpointKilledInFlush) {
  const fs::path out = tmp_ / "run", marker = tmp_ / "marker";
  Background job(TrainCmd(out, 500, "",
                          "RDVO_TEST_PAUSE_AT=ckpt-flush RDVO_TEST_HOOK_RANK=0 RDVO_TEST_HOOK_MARKER=" + Q(marker)),
                 tmp_ / "job.log");
  ASSERT_TRUE(WaitFor([&] { return MetricsLines(out) >= 2; }, 90)) << job.Log();
  ASSERT_EQ(kill(job.pid(), SIGUSR1), 0);  // mpirun forwards SIGUSR1 to every rank
  ASSERT_TRUE(WaitFor([&] { return fs::exists(marker); }, 90)) << job.Log();
  ASSERT_EQ(kill(MarkerPid(marker), SIGKILL), 0);
  ASSERT_NE(job.Wait(30), -1) << job.Log();
  // Complete and named by `latest` before the flush began: nothing of it is missing.
  const std::string name = ReadText(out / "latest");
  ASSERT_EQ(name.size(), 14u) << name;
  const fs::path ckpt = out / name.substr(0, 13);
  EXPECT_EQ(train::ResolveCheckpoint(out.string()), ckpt.string());
  const int64_t step = StepOf(ckpt);
  EXPECT_GE(step, 2);
  EXPECT_LT(step, 500);
  ASSERT_NO_THROW(model::LoadModel(ckpt.string()));
  for (const auto& n : List(out)) EXPECT_EQ(n.find(".tmp"), std::string::npos) << Join(List(out));
  const auto r = RunCommand(TrainCmd(out, step + 2, "--resume " + Q(out)));
  ASSERT_EQ(r.exit_code, 0) << r.output;
  ExpectSameWeights(train::ResolveCheckpoint(out.string()), Reference(step + 2));
}

TEST_F(FaultTest, CheckpointWriteInterrupted) {
  const fs::path ref = Reference(4);
  for (const char* point : {"ckpt-write@2", "ckpt-latest@2"}) {
    SCOPED_TRACE(point);
    const fs::path out = tmp_ / (std::string("run-") + point), marker = tmp_ / (std::string("marker-") + point);
    // Rank 0 (the writer) is killed inside its second checkpoint (step 4).
    Background job(TrainCmd(out, 4, "--ckpt_every 2",
                            std::string("RDVO_TEST_PAUSE_AT=") + point +
                                " RDVO_TEST_HOOK_RANK=0 RDVO_TEST_HOOK_MARKER=" + Q(marker)),
                   tmp_ / "job.log");
    ASSERT_TRUE(WaitFor([&] { return fs::exists(marker); }, 90)) << job.Log();
    ASSERT_EQ(kill(MarkerPid(marker), SIGKILL), 0);
    ASSERT_NE(job.Wait(30), -1) << job.Log();
    EXPECT_EQ(ReadText(out / "latest"), "ckpt-00000002\n") << Join(List(out));
    const fs::path last = train::ResolveCheckpoint(out.string());
    EXPECT_EQ(StepOf(last), 2);
    EXPECT_NO_THROW(model::LoadModel(last.string()));
    if (std::string(point).rfind("ckpt-write", 0) == 0) {
      // Nothing of step 4 under a final name; its partial files are in the hidden temp dir.
      EXPECT_FALSE(fs::exists(out / "ckpt-00000004")) << Join(List(out));
      EXPECT_TRUE(fs::exists(out / ".ckpt-00000004.tmp" / "model.pt")) << Join(List(out));
      EXPECT_FALSE(fs::exists(out / ".ckpt-00000004.tmp" / "trainer_state.json"));
    } else {
      EXPECT_EQ(StepOf(out / "ckpt-00000004"), 4);  // complete, only `latest` was not updated
    }
    if (std::string(point).rfind("ckpt-latest", 0) == 0) continue;  // resume shown once (time budget)
    const auto r = RunCommand(TrainCmd(out, 4, "--ckpt_every 2 --resume " + Q(out)));
    ASSERT_EQ(r.exit_code, 0) << r.output;
    EXPECT_FALSE(fs::exists(out / ".ckpt-00000004.tmp")) << "stale temp dir not removed";
    EXPECT_EQ(ReadText(out / "latest"), "ckpt-00000004\n");
    ExpectSameWeights(train::ResolveCheckpoint(out.string()), ref);
  }
  // A kill between the two renames of a same-step replacement leaves `latest` naming a missing dir and
  // the old copy as .ckpt-N.old: resume still finds a complete checkpoint.
  const fs::path out = tmp_ / "run-ckpt-latest@2";
  files::WriteFileAtomic((out / "latest").string(), "ckpt-00000004\n");
  fs::rename(out / "ckpt-00000004", out / ".ckpt-00000004.old");
  EXPECT_EQ(train::ResolveCheckpoint(out.string()), (out / ".ckpt-00000004.old").string());
  fs::remove_all(out / ".ckpt-00000004.old");
  EXPECT_EQ(train::ResolveCheckpoint(out.string()), (out / "ckpt-00000002").string());
}

TEST_F(FaultTest, UnwritableOutput) {
  std::ofstream(tmp_ / "a-file") << "x\n";
  const fs::path bad = tmp_ / "a-file" / "out";
  const auto t0 = Clock::now();
  const auto r = RunCommand(TrainCmd(bad, 4));
  EXPECT_LT(Since(t0), 40.0) << "a rank-0-only error must not leave rank 1 waiting";
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("cannot create the output directory " + bad.string() + ": Not a directory"),
            std::string::npos)
      << r.output;
  const auto p = RunCommand(RdvoBin() + " preprocess --kitti-odom " + Q(tmp_ / "synth") +
                            " --height 32 --width 104 --seq-len 3 --progress=false --out " + Q(bad));
  EXPECT_EQ(p.exit_code, 1) << p.output;
  EXPECT_NE(p.output.find(bad.string()), std::string::npos) << p.output;
  EXPECT_NE(p.output.find("Not a directory"), std::string::npos) << p.output;
  EXPECT_EQ(ReadText(tmp_ / "a-file"), "x\n");
}

// Runs `script` in a private mount namespace where `mnt` is a tmpfs of `size`; returns "" and skips
// when that is not permitted (not root, no user namespaces).
bool CanMountTmpfs(const fs::path& mnt) {
  fs::create_directories(mnt);
  return RunCommand("unshare -m sh -c 'mount -t tmpfs -o size=1m tmpfs " + mnt.string() + "'").exit_code == 0;
}

TEST_F(FaultTest, DiskFullPreprocess) {
  const fs::path mnt = tmp_ / "mnt";
  if (!CanMountTmpfs(mnt)) GTEST_SKIP() << "cannot mount a tmpfs in a private mount namespace (needs root)";
  // 200 kB: the shard of 48 frames (~400 kB uncompressed, ~200+ kB compressed) does not fit.
  const std::string inner = "mount -t tmpfs -o size=150k tmpfs " + mnt.string() + " && " + RdvoBin() +
                            " preprocess --kitti-odom " + tmp_.path().string() + "/synth --height 32 --width 104" +
                            " --seq-len 3 --compression 0 --progress=false --out " + mnt.string() +
                            "/out; echo rc=\\$?; ls -a " + mnt.string() + "/out";
  const auto r = RunCommand("unshare -m sh -c \"" + inner + "\"");
  const auto rc = r.output.rfind("rc=");
  ASSERT_NE(rc, std::string::npos) << r.output;
  const std::string listing = r.output.substr(rc);
  EXPECT_EQ(listing.rfind("rc=1\n", 0), 0u) << r.output;
  EXPECT_NE(r.output.find("No space left on device"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find((mnt / "out" / "shard_00000.h5").string()), std::string::npos) << r.output;
  EXPECT_EQ(listing, "rc=1\n.\n..\n") << "files left behind after the failed write:\n" << r.output;
}

TEST_F(FaultTest, DiskFullCheckpoint) {
  const fs::path mnt = tmp_ / "mnt";
  if (!CanMountTmpfs(mnt)) GTEST_SKIP() << "cannot mount a tmpfs in a private mount namespace (needs root)";
  // Room for one tiny checkpoint (~60 MB: model.pt + optimizer.pt) but not two.
  const fs::path out = mnt / "run";
  const std::string inner = "mount -t tmpfs -o size=90m tmpfs " + mnt.string() + " && " +
                            TrainCmd(out, 4, "--ckpt_every 2") + "; echo rc=\\$?; cat " + out.string() +
                            "/latest; ls -a " + out.string() + "; du -sm " + out.string();
  const auto t0 = Clock::now();
  const auto r = RunCommand("unshare -m sh -c \"" + inner + "\"");
  EXPECT_LT(Since(t0), 50.0);
  const auto rc = r.output.rfind("rc=");
  ASSERT_NE(rc, std::string::npos) << r.output;
  const std::string listing = r.output.substr(rc);
  EXPECT_EQ(listing.rfind("rc=1\n", 0), 0u) << r.output;
  EXPECT_NE(r.output.find("cannot write checkpoint " + (out / "ckpt-00000004").string()), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("No space left on device"), std::string::npos) << r.output;
  // `latest` still names the complete first checkpoint; nothing partial is left (beside it: the TensorBoard
  // events file and metrics.jsonl).
  EXPECT_TRUE(std::regex_search(listing, std::regex("^rc=1\nckpt-00000002\n\\.\n\\.\\.\nckpt-00000002\n"
                                                    "events\\.out\\.tfevents\\.[^\n]+\nlatest\nmetrics\\.jsonl\n")))
      << r.output;
  EXPECT_EQ(listing.find("ckpt-00000004"), std::string::npos) << r.output;
  EXPECT_EQ(listing.find(".tmp"), std::string::npos) << r.output;
}

TEST_F(FaultTest, PreprocessKilledMidShard) {
  // 4 drives of 16 frames (160 kB each at 32x104); a 0.35 MB cap puts 2 drives in each of 2 shards.
  const auto s = RunCommand(RdvoBin() + " synth --out " + Q(tmp_ / "synth4") +
                            " --num-sequences 4 --frames 16 --height 32 --width 104 --seed 9");
  ASSERT_EQ(s.exit_code, 0) << s.output;
  auto cmd = [&](const fs::path& out) {
    return RdvoBin() + " preprocess --kitti-odom " + Q(tmp_ / "synth4") +
           " --height 32 --width 104 --seq-len 3 --shard-size-mb 0.35 --jobs 1 --progress=false --out " + Q(out);
  };
  const fs::path ref = tmp_ / "ref", out = tmp_ / "out", marker = tmp_ / "marker";
  const auto r0 = RunCommand(cmd(ref));
  ASSERT_EQ(r0.exit_code, 0) << r0.output;
  ASSERT_EQ(List(ref), (std::vector<std::string>{"manifest.json", "shard_00000.h5", "shard_00001.h5"}));
  {
    // Killed after the 3rd drive, i.e. the first drive of shard 1 is in its temp file.
    Background job("RDVO_TEST_PAUSE_AT=shard-write@3 RDVO_TEST_HOOK_MARKER=" + Q(marker) + " " + cmd(out),
                   tmp_ / "pre.log");
    ASSERT_TRUE(WaitFor([&] { return fs::exists(marker); }, 60)) << job.Log();
    ASSERT_EQ(kill(MarkerPid(marker), SIGKILL), 0);
    ASSERT_EQ(job.Wait(20), 128 + SIGKILL);
  }
  const auto names = List(out);
  ASSERT_EQ(names.size(), 2u) << Join(names);
  EXPECT_EQ(names[0], "shard_00000.h5");
  EXPECT_EQ(names[1].rfind("shard_00001.h5.tmp.", 0), 0u) << "the partial shard must only exist under a temp name";
  EXPECT_EQ(ReadText(out / "shard_00000.h5"), ReadText(ref / "shard_00000.h5"));
  const auto r1 = RunCommand(cmd(out));
  ASSERT_EQ(r1.exit_code, 0) << r1.output;
  EXPECT_NE(r1.output.find("1 shards written, 1 reused"), std::string::npos) << r1.output;
  EXPECT_EQ(List(out), List(ref)) << "stale temp file left behind";
  for (const auto& name : List(ref))
    EXPECT_TRUE(ReadText(out / name) == ReadText(ref / name)) << name << " differs from the uninterrupted run";
}

}  // namespace
}  // namespace rdvo
