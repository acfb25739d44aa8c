// Shards on a file system without file locks (preprocess/hdf5_access.h). ctest preloads
// preprocess/nolock_shim.c into this binary and everything it starts (LD_PRELOAD): flock() and fcntl()
// locks on files below $RDVO_NOLOCK_DIR fail with $RDVO_NOLOCK_ERRNO, as on NFS without lockd (ENOLCK)
// or Lustre mounted without flock (ENOSYS).
//  - control: the shim is loaded and refuses locks there (only there), and HDF5's default open of a shard
//    there fails with "unable to lock file", the pitfall users hit;
//  - readers take no lock: ShardReader, `rdvo inspect --verify` and 2-rank `rdvo train` read the shards;
//  - writers lock best effort: ENOSYS is skipped, ENOLCK fails naming HDF5_USE_FILE_LOCKING and leaves no
//    file behind, HDF5_USE_FILE_LOCKING=FALSE writes the same bytes, and =TRUE binds readers too.
#include <dlfcn.h>
#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cerrno>
#include <cstring>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "preprocess/hdf5_access.h"
#include "preprocess/shard.h"
#include "tests/test_util.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;
using testing::RunCommand;

// HDF5 reads HDF5_USE_FILE_LOCKING once, when it initialises: clear a value inherited from the caller's
// shell before any HDF5 call, so that these tests see rdvo's own property lists (the cases that need the
// variable set it for one child process).
const bool kEnvironmentCleared = [] { return unsetenv("HDF5_USE_FILE_LOCKING") == 0; }();

using RefusalCounter = long (*)();
RefusalCounter ShimRefusals() {
  return reinterpret_cast<RefusalCounter>(dlsym(RTLD_DEFAULT, "rdvo_nolock_shim_refusals"));
}

std::string Q(const fs::path& p) { return "'" + p.string() + "'"; }

std::string ReadBytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

// Every file in `dir` (recursively) whose name contains `part`.
std::vector<fs::path> FilesNamed(const fs::path& dir, const std::string& part) {
  std::vector<fs::path> found;
  if (!fs::exists(dir)) return found;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.path().filename().string().find(part) != std::string::npos) found.push_back(e.path());
  return found;
}

// One 3-frame drive of 8x12 images whose pixels encode (frame, row, column).
struct SmallDrive {
  DriveMeta meta;
  std::vector<cv::Mat> images;
  SmallDrive() {
    meta.name = "lockless";
    meta.height = 8;
    meta.width = 12;
    meta.seq_len = 2;
    meta.has_depth = false;
    for (int f = 0; f < 3; ++f) {
      cv::Mat im(meta.height, meta.width, CV_8UC3);
      for (int r = 0; r < im.rows; ++r)
        for (int c = 0; c < im.cols; ++c) im.at<cv::Vec3b>(r, c) = cv::Vec3b(40 * f, 10 * r, 7 * c);
      images.push_back(im);
      Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
      T(0, 3) = f;
      meta.T_world_cam.push_back(T);
      meta.source_index.push_back(f);
      meta.source_files.push_back("frame" + std::to_string(f) + ".png");
      meta.timestamps.push_back(f);
    }
    meta.windows = {{0, 1}, {1, 2}};
  }
  ShardSummary Write(const fs::path& path) const {
    ShardWriter w(path.string(), ShardWriterOptions{});
    w.AddDrive(meta, images, {});
    return w.Finish();
  }
};

class FileLock : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(kEnvironmentCleared);
    ASSERT_NE(ShimRefusals(), nullptr)
        << "preprocess/nolock_shim.c is not loaded, so no lock failure is simulated: run this test through "
           "ctest, which sets LD_PRELOAD to the built rdvo_nolock_shim module";
    nolock_ = fs::canonical(tmp_.path()) / "nolock-fs";
    fs::create_directories(nolock_);
    setenv("RDVO_NOLOCK_DIR", nolock_.c_str(), 1);
    setenv("RDVO_NOLOCK_ERRNO", "ENOLCK", 1);
  }
  void TearDown() override {
    unsetenv("RDVO_NOLOCK_DIR");
    unsetenv("RDVO_NOLOCK_ERRNO");
  }
  // A shard written where locks work, then moved below the lock-less folder.
  ShardSummary ShardInNoLockFolder(const fs::path& name) {
    const fs::path elsewhere = tmp_ / name;
    ShardSummary s = drive_.Write(elsewhere);
    fs::rename(elsewhere, nolock_ / name);
    return s;
  }
  long Refusals() const { return ShimRefusals()(); }

  testing::TempDir tmp_{"rdvo-nolock"};
  fs::path nolock_;
  SmallDrive drive_;
};

TEST_F(FileLock, ShimRefusesLockCallsBelowItsFolderOnly) {
  const fs::path inside = nolock_ / "f", outside = tmp_ / "f";
  std::ofstream(inside) << "x";
  std::ofstream(outside) << "x";
  const int in_fd = open(inside.c_str(), O_RDWR), out_fd = open(outside.c_str(), O_RDWR);
  ASSERT_GE(in_fd, 0);
  ASSERT_GE(out_fd, 0);
  const long before = Refusals();
  errno = 0;
  EXPECT_EQ(flock(in_fd, LOCK_SH | LOCK_NB), -1);
  EXPECT_EQ(errno, ENOLCK);
  struct flock fl {};
  fl.l_type = F_WRLCK;
  fl.l_whence = SEEK_SET;
  errno = 0;
  EXPECT_EQ(fcntl(in_fd, F_SETLK, &fl), -1);
  EXPECT_EQ(errno, ENOLCK);
  errno = 0;
  EXPECT_EQ(fcntl(in_fd, F_OFD_SETLK, &fl), -1);
  EXPECT_EQ(errno, ENOLCK);
  setenv("RDVO_NOLOCK_ERRNO", "ENOSYS", 1);
  errno = 0;
  EXPECT_EQ(flock(in_fd, LOCK_EX | LOCK_NB), -1);
  EXPECT_EQ(errno, ENOSYS);
  EXPECT_EQ(Refusals(), before + 4);
  // Elsewhere the C library's locks work as usual, and other fcntl commands pass through below the folder.
  EXPECT_EQ(flock(out_fd, LOCK_EX | LOCK_NB), 0) << std::strerror(errno);
  EXPECT_EQ(fcntl(out_fd, F_SETLK, &fl), 0) << std::strerror(errno);
  EXPECT_GE(fcntl(in_fd, F_GETFL), 0);
  EXPECT_EQ(Refusals(), before + 4);
  close(in_fd);
  close(out_fd);
}

// The control: HDF5's default file access fails on the lock-less folder, exactly the users' pitfall.
TEST_F(FileLock, DefaultFileAccessFailsThereWithUnableToLock) {
  ShardInNoLockFolder("a.h5");
  const std::string path = (nolock_ / "a.h5").string();
  std::lock_guard<std::mutex> lock(Hdf5Mutex());
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const long before = Refusals();
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  EXPECT_LT(file, 0) << "HDF5 opened " << path << " with its default file access although flock() failed";
  const std::string why = Hdf5OpenFailure("cannot open file");
  EXPECT_NE(why.find("the file system refused HDF5's file lock (No locks available)"), std::string::npos) << why;
  EXPECT_NE(why.find("set HDF5_USE_FILE_LOCKING=FALSE"), std::string::npos) << why;
  EXPECT_GT(Refusals(), before);
  if (file >= 0) H5Fclose(file);
  // ENOSYS ("not implemented") is different: HDF5 skips it when the library default says best-effort
  // (Debian builds it so); a build with plain locking fails there too.
  setenv("RDVO_NOLOCK_ERRNO", "ENOSYS", 1);
  const hid_t defaults = H5Pcreate(H5P_FILE_ACCESS);
  hbool_t use_locks = false, ignore_when_disabled = false;
  ASSERT_GE(H5Pget_file_locking(defaults, &use_locks, &ignore_when_disabled), 0);
  H5Pclose(defaults);
  EXPECT_TRUE(use_locks);
  const hid_t again = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  EXPECT_EQ(again >= 0, static_cast<bool>(ignore_when_disabled));
  if (again >= 0) H5Fclose(again);
}

TEST_F(FileLock, ShardReaderTakesNoLockAndReadsTheData) {
  const ShardSummary written = ShardInNoLockFolder("a.h5");
  const long before = Refusals();
  ShardReader reader((nolock_ / "a.h5").string());
  reader.VerifyAll();
  EXPECT_EQ(reader.ContentChecksum(), written.checksum);
  ASSERT_EQ(reader.drives().size(), 1u);
  EXPECT_EQ(reader.drives()[0].windows, drive_.meta.windows);
  for (int64_t f = 0; f < 3; ++f) {
    const cv::Mat im = reader.ReadImage(0, f);
    EXPECT_EQ(cv::norm(im, drive_.images[f], cv::NORM_INF), 0.0) << "frame " << f;
  }
  EXPECT_EQ(Refusals(), before) << "the reader asked for a file lock";
}

TEST_F(FileLock, WriterLocksBestEffortAndNamesTheSwitchWhenRefused) {
  // ENOSYS: the lock is tried, skipped, and the shard written.
  setenv("RDVO_NOLOCK_ERRNO", "ENOSYS", 1);
  const long before = Refusals();
  const ShardSummary s = drive_.Write(nolock_ / "a.h5");
  EXPECT_GT(Refusals(), before) << "the writer did not ask for a file lock";
  EXPECT_EQ(ShardReader((nolock_ / "a.h5").string()).ContentChecksum(), s.checksum);
  // Any other refusal: one error naming the file, the cause and the switch; no temporary left behind.
  setenv("RDVO_NOLOCK_ERRNO", "ENOLCK", 1);
  const std::string path = (nolock_ / "b.h5").string();
  try {
    drive_.Write(path);
    ADD_FAILURE() << "the writer ignored a refused lock (ENOLCK)";
  } catch (const std::runtime_error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.rfind(path + ".tmp.", 0), 0u) << msg;
    EXPECT_NE(msg.find(": HDF5 error: cannot create file: the file system refused HDF5's file lock (No locks "
                       "available); on a file system without locks set HDF5_USE_FILE_LOCKING=FALSE"),
              std::string::npos)
        << msg;
  }
  EXPECT_TRUE(FilesNamed(nolock_, "b.h5").empty());
}

// The binary end to end: preprocess writes there (with the switch), inspect and 2-rank training read.
TEST_F(FileLock, PreprocessInspectAndTrainOnALocklessFolder) {
  const std::string bin = testing::RdvoBin();
  RDVO_REQUIRE_PREREQUISITE(fs::exists(bin), "the rdvo binary at " + bin);
  const auto synth = RunCommand(bin + " synth --out " + Q(tmp_ / "synth") +
                                " --num-sequences 2 --frames 12 --height 32 --width 104 --seed 4");
  ASSERT_EQ(synth.exit_code, 0) << synth.output;
  const std::string preprocess = bin + " preprocess --kitti-odom " + Q(tmp_ / "synth") +
                                 " --sequences 00,01 --height 32 --width 104 --seq-len 3 --progress=false --out ";
  // Refused lock, nothing set: exit 1, one error naming the shard and the switch, no file left.
  const auto refused = RunCommand(preprocess + Q(nolock_ / "refused"));
  EXPECT_EQ(refused.exit_code, 1) << refused.output;
  EXPECT_NE(refused.output.find("rdvo preprocess: error: " + (nolock_ / "refused" / "shard_00000.h5").string() +
                                ".tmp."),
            std::string::npos)
      << refused.output;
  EXPECT_NE(refused.output.find("refused HDF5's file lock (No locks available); on a file system without locks set "
                                "HDF5_USE_FILE_LOCKING=FALSE"),
            std::string::npos)
      << refused.output;
  EXPECT_TRUE(FilesNamed(nolock_ / "refused", ".h5").empty());
  // HDF5_USE_FILE_LOCKING=FALSE (honoured over rdvo's property list); ENOSYS needs no switch.
  const auto unlocked = RunCommand("HDF5_USE_FILE_LOCKING=FALSE " + preprocess + Q(nolock_ / "shards"));
  ASSERT_EQ(unlocked.exit_code, 0) << unlocked.output;
  const auto enosys = RunCommand("RDVO_NOLOCK_ERRNO=ENOSYS " + preprocess + Q(nolock_ / "enosys"));
  ASSERT_EQ(enosys.exit_code, 0) << enosys.output;
  const fs::path shard = nolock_ / "shards" / "shard_00000.h5";
  ASSERT_TRUE(fs::exists(shard));
  EXPECT_EQ(ReadBytes(shard), ReadBytes(nolock_ / "enosys" / "shard_00000.h5"));

  // Readers, ENOLCK: inspect reads every dataset and matches the manifest's checksums.
  const auto dir = RunCommand(bin + " inspect " + Q(nolock_ / "shards") + " --json --verify");
  ASSERT_EQ(dir.exit_code, 0) << dir.output;
  const auto j = nlohmann::json::parse(dir.output.substr(dir.output.find('{')));
  EXPECT_EQ(j["checksum_status"], "verified");
  ASSERT_FALSE(j["shards"].empty());
  for (const auto& s : j["shards"]) EXPECT_TRUE(s["matches_manifest"].get<bool>()) << s.dump();
  const auto one = RunCommand(bin + " inspect " + Q(shard) + " --verify");
  EXPECT_EQ(one.exit_code, 0) << one.output;
  EXPECT_NE(one.output.find("checksum verified"), std::string::npos) << one.output;
  // HDF5_USE_FILE_LOCKING=TRUE wins over rdvo's lock-free readers (HDF5's rule): the error says so.
  const auto forced = RunCommand("HDF5_USE_FILE_LOCKING=TRUE " + bin + " inspect " + Q(shard));
  EXPECT_EQ(forced.exit_code, 1) << forced.output;
  EXPECT_NE(forced.output.find(shard.string() + ": HDF5 error: cannot open file: the file system refused HDF5's "
                               "file lock (No locks available) (HDF5_USE_FILE_LOCKING is set to 'TRUE')"),
            std::string::npos)
      << forced.output;

  // The training data path: 2 ranks read the shards (ShardDataset) for 2 steps and checkpoint elsewhere.
  const auto train = RunCommand("mpirun -np 2 --oversubscribe --bind-to none -x OMP_NUM_THREADS " + bin +
                                " train --data " + Q(nolock_ / "shards") + " --out " + Q(tmp_ / "run") +
                                " --config tiny --threads 1 --epochs 10 --max_steps 2 --seed 1");
  EXPECT_EQ(train.exit_code, 0) << train.output;
  EXPECT_TRUE(fs::exists(tmp_ / "run" / "latest")) << train.output;
}

}  // namespace
}  // namespace rdvo::preprocess
