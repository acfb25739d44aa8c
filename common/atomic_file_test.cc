#include "common/atomic_file.h"

#include "tests/test_util.h"

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace rdvo::files {
namespace {

namespace fs = std::filesystem;

// Child mode of SyncsTheFileBeforeTheRenameAndTheFolderAfter: this binary re-executed under strace
// writes one file and exits before GoogleTest starts.
[[maybe_unused]] const bool kChildMode = [] {
  const char* target = std::getenv("RDVO_ATOMIC_FILE_CHILD");
  if (target == nullptr) return false;
  const bool sync = std::getenv("RDVO_ATOMIC_FILE_NOSYNC") == nullptr;
  try {
    WriteFileAtomic(target, "durable\n", sync ? Durability::kSync : Durability::kNoSync);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s\n", e.what());
    std::_Exit(1);
  }
  std::_Exit(0);
}();

class AtomicFileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("rdvo_atomic_file_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::permissions(dir_, fs::perms::owner_all, ec);
    fs::remove_all(dir_, ec);
  }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  static std::string Read(const std::string& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }
  std::vector<std::string> Listing() const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir_)) names.push_back(e.path().filename().string());
    return names;
  }
  // Lowers RLIMIT_FSIZE for the scope: a write past `bytes` fails with EFBIG (SIGXFSZ ignored), the
  // deterministic stand-in for a full disk.
  struct FileSizeLimit {
    explicit FileSizeLimit(rlim_t bytes) {
      getrlimit(RLIMIT_FSIZE, &saved);
      old_handler = std::signal(SIGXFSZ, SIG_IGN);
      rlimit lim = saved;
      lim.rlim_cur = bytes;
      setrlimit(RLIMIT_FSIZE, &lim);
    }
    ~FileSizeLimit() {
      setrlimit(RLIMIT_FSIZE, &saved);
      std::signal(SIGXFSZ, old_handler);
    }
    rlimit saved{};
    void (*old_handler)(int) = nullptr;
  };
  fs::path dir_;
};

TEST_F(AtomicFileTest, WritesAndReplacesWholeFiles) {
  const std::string p = Path("a.txt");
  WriteFileAtomic(p, "first");
  EXPECT_EQ(Read(p), "first");
  WriteFileAtomic(p, std::string("second\0bytes", 12), Durability::kNoSync);
  EXPECT_EQ(Read(p), std::string("second\0bytes", 12));
  EXPECT_EQ(Listing(), std::vector<std::string>{"a.txt"});
}

TEST_F(AtomicFileTest, TempNames) {
  const std::string pid = std::to_string(::getpid());
  EXPECT_EQ(TempPathFor("/x/y/d.png"), "/x/y/d.png.tmp." + pid);
  EXPECT_EQ(TempPathFor("/x/y/d.png", true), "/x/y/.tmp." + pid + ".d.png");
  EXPECT_EQ(TempPathFor("d.png", true), ".tmp." + pid + ".d.png");
}

TEST_F(AtomicFileTest, FailedWriteKeepsTheOldFileAndLeavesNoTemp) {
  const std::string p = Path("state.json");
  WriteFileAtomic(p, "old");
  const std::string big(1 << 16, 'x');
  {
    FileSizeLimit limit(4096);
    try {
      WriteFileAtomic(p, big);
      FAIL() << "a write past RLIMIT_FSIZE must throw";
    } catch (const std::runtime_error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(p), std::string::npos) << msg;
      EXPECT_NE(msg.find("File too large"), std::string::npos) << msg;
    }
  }
  EXPECT_EQ(Read(p), "old");
  EXPECT_EQ(Listing(), std::vector<std::string>{"state.json"});
}

TEST_F(AtomicFileTest, AbandonedStreamRemovesItsTemp) {
  const std::string p = Path("model.pt");
  {
    AtomicFile f(p);
    f.Write("abc", 3);
    EXPECT_TRUE(fs::exists(f.temp_path()));
  }
  EXPECT_FALSE(fs::exists(p));
  EXPECT_TRUE(Listing().empty());
  AtomicFile g(p);
  g.Write("abc", 3);
  g.Write("def", 3);
  g.Commit();
  EXPECT_EQ(Read(p), "abcdef");
  EXPECT_THROW(g.Commit(), std::logic_error);
  EXPECT_THROW(g.Write("x", 1), std::logic_error);
}

TEST_F(AtomicFileTest, MissingOrUnwritableFolderIsOneClearError) {
  try {
    WriteFileAtomic(Path("nope/a.txt"), "x");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("does not exist"), std::string::npos) << e.what();
  }
  if (::geteuid() != 0) {  // root ignores directory permissions
    fs::permissions(dir_, fs::perms::owner_read | fs::perms::owner_exec);
    EXPECT_THROW(WriteFileAtomic(Path("a.txt"), "x"), std::runtime_error);
    fs::permissions(dir_, fs::perms::owner_all);
  }
}

TEST_F(AtomicFileTest, CommitFileRenamesOrRemovesTheTemp) {
  const std::string p = Path("d.png");
  const std::string tmp = TempPathFor(p, true);
  std::ofstream(tmp) << "png";
  CommitFile(tmp, p);
  EXPECT_EQ(Read(p), "png");
  EXPECT_FALSE(fs::exists(tmp));
  // A rename that cannot happen (the target is a non-empty directory): the temp is removed, the
  // error names the final path.
  fs::create_directories(Path("dir/inner"));
  std::ofstream(tmp) << "png";
  try {
    CommitFile(tmp, Path("dir"));
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(Path("dir")), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(tmp));
  EXPECT_THROW(CommitFile(Path("missing.tmp"), Path("m")), std::runtime_error);
}

TEST_F(AtomicFileTest, WriteViaTempFileCommitsOrCleansUp) {
  const std::string p = Path("preview.png");
  std::string seen;
  WriteViaTempFile(p, "PNG", [&](const std::string& tmp) {
    seen = tmp;
    std::ofstream(tmp) << "img";
    return true;
  });
  EXPECT_EQ(seen, TempPathFor(p, true)) << "the writer gets a temp name keeping the extension";
  EXPECT_EQ(Read(p), "img");
  // The writer reports failure after leaving a partial file: removed, error names the path + what.
  try {
    WriteViaTempFile(Path("bad.png"), "preview", [&](const std::string& tmp) {
      std::ofstream(tmp) << "partial";
      return false;
    });
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_EQ(std::string(e.what()), Path("bad.png") + ": cannot write preview");
  }
  EXPECT_THROW(WriteViaTempFile(Path("thrown.png"), "PNG",
                                [&](const std::string& tmp) -> bool {
                                  std::ofstream(tmp) << "partial";
                                  throw std::runtime_error("encoder failed");
                                }),
               std::runtime_error);
  EXPECT_EQ(Listing(), std::vector<std::string>{"preview.png"});
}

TEST_F(AtomicFileTest, CommitDirectoryMovesAWholeTree) {
  fs::create_directories(Path(".ckpt.tmp"));
  WriteFileAtomic(Path(".ckpt.tmp/model.pt"), "weights");
  CommitDirectory(Path(".ckpt.tmp"), Path("ckpt"));
  EXPECT_EQ(Read(Path("ckpt/model.pt")), "weights");
  EXPECT_FALSE(fs::exists(Path(".ckpt.tmp")));
  EXPECT_THROW(SyncDirectory(Path("absent")), std::runtime_error);
}

// The durability order seen from outside the process (strace): the temp file is fsync'd before the
// rename and the folder after it; kNoSync renames without any fsync.
TEST_F(AtomicFileTest, SyncsTheFileBeforeTheRenameAndTheFolderAfter) {
  RDVO_REQUIRE_PREREQUISITE(std::system("strace -V >/dev/null 2>&1") == 0, "strace (scripts/setup.sh installs it)");
  const std::string self = fs::read_symlink("/proc/self/exe").string();
  for (const bool sync : {true, false}) {
    SCOPED_TRACE(sync ? "kSync" : "kNoSync");
    const std::string target = Path(sync ? "synced.txt" : "unsynced.txt");
    const std::string log = Path(sync ? "strace_sync.log" : "strace_nosync.log");
    const std::string cmd = "RDVO_ATOMIC_FILE_CHILD='" + target + "'" + (sync ? "" : " RDVO_ATOMIC_FILE_NOSYNC=1") +
                            " strace -qq -e trace=openat,fsync,rename,close -o '" + log + "' '" + self + "' 2>&1";
    ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    EXPECT_EQ(Read(target), "durable\n");
    std::vector<std::string> lines;
    {
      std::ifstream in(log);
      for (std::string l; std::getline(in, l);) lines.push_back(l);
    }
    const std::regex open_tmp("openat\\(AT_FDCWD, \"" + target + "\\.tmp\\.[0-9]+\", O_WRONLY.* = ([0-9]+)$");
    const std::regex open_dir("openat\\(AT_FDCWD, \"" + dir_.string() + "\", O_RDONLY.* = ([0-9]+)$");
    const std::regex rename("rename\\(\"" + target + "\\.tmp\\.[0-9]+\", \"" + target + "\"\\) = 0$");
    int at_open = -1, at_fsync_file = -1, at_rename = -1, at_open_dir = -1, at_fsync_dir = -1, fsyncs = 0;
    std::string file_fd, dir_fd;
    for (int i = 0; i < static_cast<int>(lines.size()); ++i) {
      std::smatch m;
      const std::string& l = lines[static_cast<size_t>(i)];
      if (l.rfind("fsync(", 0) == 0) ++fsyncs;
      if (at_open < 0 && std::regex_search(l, m, open_tmp)) {
        at_open = i;
        file_fd = m[1];
      } else if (at_open >= 0 && at_fsync_file < 0 && l.rfind("fsync(" + file_fd + ")", 0) == 0) {
        at_fsync_file = i;
      } else if (at_rename < 0 && std::regex_search(l, rename)) {
        at_rename = i;
      } else if (at_rename >= 0 && at_open_dir < 0 && std::regex_search(l, m, open_dir)) {
        at_open_dir = i;
        dir_fd = m[1];
      } else if (at_open_dir >= 0 && at_fsync_dir < 0 && l.rfind("fsync(" + dir_fd + ")", 0) == 0) {
        at_fsync_dir = i;
      }
    }
    std::string trace;
    for (const auto& l : lines) trace += l + "\n";
    ASSERT_GE(at_open, 0) << trace;
    ASSERT_GT(at_rename, at_open) << trace;
    if (sync) {
      EXPECT_GT(at_fsync_file, at_open) << trace;
      EXPECT_LT(at_fsync_file, at_rename) << trace;
      EXPECT_GT(at_fsync_dir, at_open_dir) << trace;
      EXPECT_GT(at_open_dir, at_rename) << trace;
    } else {
      EXPECT_EQ(fsyncs, 0) << trace;
    }
  }
}

TEST_F(AtomicFileTest, AppendLineAddsWholeLinesOnly) {
  const std::string p = Path("metrics.jsonl");
  AppendLine(p, "{\"step\":1}");
  AppendLine(p, "{\"step\":2}");
  EXPECT_EQ(Read(p), "{\"step\":1}\n{\"step\":2}\n");
  {
    FileSizeLimit limit(Read(p).size() + 5);
    EXPECT_THROW(AppendLine(p, "{\"step\":3, \"long\": true}"), std::runtime_error);
  }
  EXPECT_EQ(Read(p), "{\"step\":1}\n{\"step\":2}\n") << "a cut-short line must be taken back";
  EXPECT_THROW(AppendLine(Path("no/such/dir.jsonl"), "x"), std::runtime_error);
}

}  // namespace
}  // namespace rdvo::files
