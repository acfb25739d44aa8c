// Helpers shared by rdvo's tests: locating ../shared/data and the rdvo binary, temp dirs, running commands.
#pragma once

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

namespace rdvo::testing {

// The source tree: $RDVO_SOURCE_DIR (set by CTest), else two levels above this test binary's folder
// (build/<folder>/test -> the tree holding build/).
inline std::filesystem::path SourceDir() {
  if (const char* env = std::getenv("RDVO_SOURCE_DIR")) return std::filesystem::path(env);
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::filesystem::current_path() : self.parent_path().parent_path().parent_path();
}

// ../shared/data (or $RDVO_SHARED_DATA); empty when absent.
inline std::filesystem::path SharedData() {
  namespace fs = std::filesystem;
  if (const char* env = std::getenv("RDVO_SHARED_DATA")) {
    if (fs::is_directory(env)) return fs::path(env);
  }
  for (const fs::path& p : {SourceDir() / ".." / "shared" / "data", fs::path("../shared/data")})
    if (fs::is_directory(p)) return fs::canonical(p);
  return {};
}

// True when the environment variable CI is set (and not "0" / "false"): .ci/run exports CI=1.
inline bool UnderCi() {
  const char* v = std::getenv("CI");
  return v && *v && std::string(v) != "0" && std::string(v) != "false";
}

// A prerequisite that the project installs (scripts/setup.sh: python3 with torch and numpy, strace), builds
// (the rdvo binary) or is given (../shared/data, which CI always has). Missing: the test is skipped on a
// developer's machine (listed by the skip report, tests/skip_report.h) and fails under CI, naming it.
// A statement in a test body or SetUp(); `prerequisite` is a string naming what is missing.
#define RDVO_REQUIRE_PREREQUISITE(available, prerequisite)                                        \
  switch (0)                                                                                      \
  case 0:                                                                                         \
  default:                                                                                        \
    if (available) {                                                                              \
    } else if (::rdvo::testing::UnderCi())                                                        \
      FAIL() << "missing prerequisite (CI is set, so this fails instead of skipping): " << (prerequisite); \
    else                                                                                          \
      GTEST_SKIP() << "missing prerequisite: " << (prerequisite)

#define RDVO_REQUIRE_SHARED_DATA(var)                                                         \
  const std::filesystem::path var = ::rdvo::testing::SharedData();                            \
  RDVO_REQUIRE_PREREQUISITE(!var.empty(), "../shared/data (real KITTI samples)")

// Path of the built `rdvo` binary: $RDVO_BIN (set by CTest), else build/apps/rdvo next to this test
// binary's folder (tests live in build/<folder>/), else `rdvo` on PATH.
inline std::string RdvoBin() {
  if (const char* env = std::getenv("RDVO_BIN")) return env;
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const std::filesystem::path candidate = self.parent_path().parent_path() / "apps" / "rdvo";
    if (std::filesystem::exists(candidate)) return candidate.string();
  }
  return "rdvo";
}

// A fresh directory under the system temp dir, removed when the object dies.
// RDVO_TEST_TIMEOUT_SCALE (default 1): every timeout of a test is multiplied by it (slow machines,
// sanitizer builds). A timeout only bounds a wait for an event; it never measures speed.
inline double TimeoutScale() {
  const char* s = std::getenv("RDVO_TEST_TIMEOUT_SCALE");
  const double v = s ? std::atof(s) : 1.0;
  return v > 0 ? v : 1.0;
}

class TempDir {
 public:
  explicit TempDir(const std::string& tag = "rdvo") {
    std::string tmpl = (std::filesystem::temp_directory_path() / (tag + "-XXXXXX")).string();
    char* made = mkdtemp(tmpl.data());
    if (!made) throw std::runtime_error("mkdtemp failed for " + tmpl);
    path_ = made;
  }
  ~TempDir() {
    std::error_code ec;
    if (!std::getenv("RDVO_KEEP_TMP")) std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& s) const { return path_ / s; }

 private:
  std::filesystem::path path_;
};

struct CommandResult {
  int exit_code = -1;
  std::string output;  // stdout + stderr
};

// Runs a shell command, capturing stdout+stderr.
inline CommandResult RunCommand(const std::string& cmd) {
  CommandResult r;
  FILE* pipe = popen((cmd + " 2>&1").c_str(), "r");
  if (!pipe) return r;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof(buf), pipe)) > 0) r.output.append(buf, n);
  const int status = pclose(pipe);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return r;
}

// Runs a shell command with its stdout redirected to `out` and returns that file parsed as JSON
// (stderr is in the failure message). A non-zero exit or non-JSON output is a test failure.
inline nlohmann::json RunJsonCommand(const std::string& cmd, const std::filesystem::path& out) {
  const CommandResult r = RunCommand("(" + cmd + " > '" + out.string() + "')");
  EXPECT_EQ(r.exit_code, 0) << cmd << "\n" << r.output;
  std::ifstream in(out);
  nlohmann::json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    ADD_FAILURE() << cmd << ": output is not JSON: " << e.what();
  }
  return j;
}

// Every line of a JSON-lines file (a run's metrics.jsonl), parsed.
inline std::vector<nlohmann::json> JsonLines(const std::filesystem::path& path) {
  std::vector<nlohmann::json> lines;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
  return lines;
}

// The tiny synthetic data set of the CLI training tests: `rdvo synth` (2 sequences x 24 frames at 32x104,
// seed 3, into work/synth) preprocessed into `shards` as 3-frame windows (44 windows). Returns the
// result of the first command that failed, else the last one's (exit code 0).
inline CommandResult MakeTinySynthShards(const std::filesystem::path& work, const std::filesystem::path& shards) {
  const std::string synth = "'" + (work / "synth").string() + "'";
  const CommandResult s = RunCommand(RdvoBin() + " synth --out " + synth +
                                     " --num-sequences 2 --frames 24 --height 32 --width 104 --seed 3");
  if (s.exit_code != 0) return s;
  return RunCommand(RdvoBin() + " preprocess --kitti-odom " + synth +
                    " --sequences 00,01 --height 32 --width 104 --seq-len 3 --progress=false --out '" +
                    shards.string() + "'");
}

// The last line of a JSON-lines file, parsed; null when the file is empty.
inline nlohmann::json LastJsonLine(const std::filesystem::path& path) {
  const auto lines = JsonLines(path);
  return lines.empty() ? nlohmann::json() : lines.back();
}

// Expects f() to throw a std::exception whose message contains `needle`.
template <typename F>
void ExpectError(F f, const std::string& needle) {
  try {
    f();
    ADD_FAILURE() << "no exception; expected one containing '" << needle << "'";
  } catch (const std::exception& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

}  // namespace rdvo::testing
