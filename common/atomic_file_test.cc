#include "common/atomic_file.h"

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace rdvo::files {
namespace {

namespace fs = std::filesystem;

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

TEST_F(AtomicFileTest, CommitDirectoryMovesAWholeTree) {
  fs::create_directories(Path(".ckpt.tmp"));
  WriteFileAtomic(Path(".ckpt.tmp/model.pt"), "weights");
  CommitDirectory(Path(".ckpt.tmp"), Path("ckpt"));
  EXPECT_EQ(Read(Path("ckpt/model.pt")), "weights");
  EXPECT_FALSE(fs::exists(Path(".ckpt.tmp")));
  EXPECT_THROW(SyncDirectory(Path("absent")), std::runtime_error);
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
