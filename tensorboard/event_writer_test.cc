// The event writer: CRC-32C and its mask against published values, the TFRecord framing byte for byte,
// the records of a file read back, and failures (unopenable file, full disk, stalled reader) reported
// once and never thrown. The independent reader of real training runs is tensorboard_test.cc.
#include "tensorboard/event_writer.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include <cstring>
#include <fstream>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "tensorboard/crc32c.h"
#include "tensorboard/event.pb.h"
#include "tests/test_util.h"

namespace rdvo::tensorboard {
namespace {

std::string Bytes(std::initializer_list<unsigned> v) {
  std::string s;
  for (unsigned b : v) s.push_back(static_cast<char>(b));
  return s;
}

uint32_t U32(const std::string& s, size_t at) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<unsigned char>(s[at + i]);
  return v;
}

// Splits a file into its record payloads, checking the framing (as any reader must).
std::vector<std::string> Records(const std::string& file) {
  std::vector<std::string> out;
  size_t at = 0;
  while (at < file.size()) {
    EXPECT_GE(file.size() - at, 12u);
    uint64_t len = 0;
    for (int i = 7; i >= 0; --i) len = (len << 8) | static_cast<unsigned char>(file[at + i]);
    EXPECT_EQ(U32(file, at + 8), MaskCrc(Crc32c(file.substr(at, 8))));
    EXPECT_GE(file.size() - at - 12, len + 4);
    const std::string payload = file.substr(at + 12, len);
    EXPECT_EQ(U32(file, at + 12 + len), MaskCrc(Crc32c(payload)));
    out.push_back(payload);
    at += 16 + len;
  }
  return out;
}

std::string ReadFile(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

TEST(Crc32c, KnownAnswers) {
  EXPECT_EQ(Crc32c("123456789"), 0xe3069283u);
  EXPECT_EQ(Crc32c(""), 0u);
  EXPECT_EQ(Crc32c(std::string(32, '\0')), 0x8a9136aau);  // RFC 3720, B.4
  EXPECT_EQ(Crc32c(std::string(32, '\xff')), 0x62a8ab43u);
  EXPECT_EQ(MaskCrc(0), 0xa282ead8u);
  EXPECT_EQ(MaskCrc(0xe3069283u), 0xc78ab0e5u);
}

TEST(FrameRecord, LengthCrcPayloadCrc) {
  // Expected bytes computed independently (a bitwise CRC-32C in Python).
  const std::string expected = Bytes({3, 0, 0, 0, 0, 0, 0, 0, 0xb0, 0x99, 0x49, 0x0e}) + "abc" +
                               Bytes({0x6e, 0x57, 0xf1, 0x21});
  EXPECT_EQ(FrameRecord("abc"), expected);
}

TEST(SummaryWriter, FileVersionFirstThenEventsInOrder) {
  rdvo::testing::TempDir tmp("tb-writer");
  std::vector<std::string> warnings;
  SummaryWriterOptions o;
  o.warn = [&](const std::string& m) { warnings.push_back(m); };
  std::string path;
  {
    auto w = SummaryWriter::Create(tmp.path().string(), o);
    path = w->path();
    EXPECT_EQ(std::filesystem::path(path).filename().string().rfind("events.out.tfevents.", 0), 0u) << path;
    w->AddSessionStart(1);
    w->AddScalars(1, {{"loss/total", 0.25}, {"train/lr", 1e-3}});
    cv::Mat img(4, 6, CV_8UC3, cv::Scalar(10, 20, 30));
    w->AddImage(2, "depth/preview", img);
    w->Flush();
    EXPECT_EQ(w->written(), 4);
    // A second writer in the same second gets a name of its own.
    auto w2 = SummaryWriter::Create(tmp.path().string(), o);
    EXPECT_NE(w2->path(), path);
  }
  EXPECT_TRUE(warnings.empty());
  const auto records = Records(ReadFile(path));
  ASSERT_EQ(records.size(), 4u);
  Event e;
  ASSERT_TRUE(e.ParseFromString(records[0]));
  EXPECT_EQ(e.file_version(), "brain.Event:2");
  ASSERT_TRUE(e.ParseFromString(records[1]));
  EXPECT_EQ(e.session_log().status(), SessionLog::START);
  EXPECT_EQ(e.step(), 1);
  ASSERT_TRUE(e.ParseFromString(records[2]));
  ASSERT_EQ(e.summary().value_size(), 2);
  EXPECT_EQ(e.summary().value(0).tag(), "loss/total");
  EXPECT_EQ(e.summary().value(0).simple_value(), 0.25f);
  EXPECT_EQ(e.summary().value(1).simple_value(), 1e-3f);
  EXPECT_GT(e.wall_time(), 1.6e9);
  ASSERT_TRUE(e.ParseFromString(records[3]));
  const auto& image = e.summary().value(0).image();
  EXPECT_EQ(image.height(), 4);
  EXPECT_EQ(image.width(), 6);
  EXPECT_EQ(image.colorspace(), 3);
  const std::string& png = image.encoded_image_string();
  const cv::Mat decoded = cv::imdecode(std::vector<unsigned char>(png.begin(), png.end()), cv::IMREAD_COLOR);
  ASSERT_EQ(decoded.rows, 4);
  EXPECT_EQ(decoded.at<cv::Vec3b>(0, 0), cv::Vec3b(10, 20, 30));
}

TEST(SummaryWriter, FullDiskIsReportedOnceAndNeverThrown) {
  std::vector<std::string> warnings;
  SummaryWriterOptions o;
  o.warn = [&](const std::string& m) { warnings.push_back(m); };
  SummaryWriter w("/dev/full", o);  // every write fails with ENOSPC
  for (int step = 1; step <= 20; ++step) EXPECT_NO_THROW(w.AddScalars(step, {{"loss/total", 1.0 * step}}));
  w.Flush();
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find("/dev/full"), std::string::npos) << warnings[0];
  EXPECT_NE(warnings[0].find(std::strerror(ENOSPC)), std::string::npos) << warnings[0];
  EXPECT_NE(w.error().find("/dev/full"), std::string::npos);
  EXPECT_EQ(w.written(), 0);
}

TEST(SummaryWriter, UnopenableFileIsReportedOnce) {
  rdvo::testing::TempDir tmp("tb-writer");
  std::vector<std::string> warnings;
  SummaryWriterOptions o;
  o.warn = [&](const std::string& m) { warnings.push_back(m); };
  const std::string path = (tmp.path() / "missing" / "events.out.tfevents.1.h").string();
  SummaryWriter w(path, o);
  w.AddScalars(1, {{"a", 1}});
  w.Flush();
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_NE(warnings[0].find(path + ": cannot open"), std::string::npos) << warnings[0];
  EXPECT_FALSE(std::filesystem::exists(path));
}

// A reader that stops reading (a stalled file system): the writer thread blocks in write(2), the queue
// fills, further events are dropped with one warning, and Add*() never blocks the caller.
TEST(SummaryWriter, StalledFileDropsEventsWithoutBlocking) {
  rdvo::testing::TempDir tmp("tb-writer");
  const std::string fifo = (tmp.path() / "fifo").string();
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0) << std::strerror(errno);
  const int reader = ::open(fifo.c_str(), O_RDONLY | O_NONBLOCK);  // so that the writers' opens return
  ASSERT_GE(reader, 0);
  // Fill the pipe first: the writer's first write(2) then blocks until the reader reads.
  const int filler = ::open(fifo.c_str(), O_WRONLY | O_NONBLOCK);
  ASSERT_GE(filler, 0);
  size_t filled = 0;
  const std::string chunk(4096, 'x');
  for (ssize_t n; (n = ::write(filler, chunk.data(), chunk.size())) > 0;) filled += static_cast<size_t>(n);
  ASSERT_EQ(errno, EAGAIN);
  ::close(filler);
  std::vector<std::string> warnings;
  std::mutex warnings_mutex;
  SummaryWriterOptions o;
  o.max_pending = 4;
  o.warn = [&](const std::string& m) {
    std::lock_guard<std::mutex> lock(warnings_mutex);
    warnings.push_back(m);
  };
  std::string drained;
  std::thread drain;
  int64_t dropped = 0;
  {
    SummaryWriter w(fifo, o);
    for (int step = 1; step <= 100; ++step) w.AddScalars(step, {{"loss/total", 1.0 * step}});
    dropped = w.dropped();
    EXPECT_GE(dropped, 100 - 4);  // the queue holds 4 (one more while the thread is in write(2))
    EXPECT_TRUE(w.error().empty()) << w.error();
    {
      std::lock_guard<std::mutex> lock(warnings_mutex);
      ASSERT_EQ(warnings.size(), 1u);
      EXPECT_NE(warnings[0].find("fell 4 events behind"), std::string::npos) << warnings[0];
    }
    // Unblock the writer: read until it closes the file (its destructor, after writing what is queued).
    ::fcntl(reader, F_SETFL, 0);
    drain = std::thread([&] {
      char buf[65536];
      for (ssize_t n; (n = ::read(reader, buf, sizeof(buf))) > 0;) drained.append(buf, static_cast<size_t>(n));
    });
    w.Flush();
    EXPECT_EQ(w.written(), 1 + 100 - dropped);
  }
  drain.join();
  ::close(reader);
  // Behind the filler: the file_version record, then the accepted events in order, whole.
  ASSERT_GT(drained.size(), filled);
  const auto records = Records(drained.substr(filled));
  ASSERT_EQ(static_cast<int64_t>(records.size()), 1 + 100 - dropped);
  Event e;
  ASSERT_TRUE(e.ParseFromString(records[0]));
  EXPECT_EQ(e.file_version(), "brain.Event:2");
  // Which steps were accepted depends on when the writer thread took the first record into write(2)
  // (e.g. 1, 2, 3, 4 or 1, 2, 3, 5): in order, each once, each whole.
  int64_t last = 0;
  for (size_t k = 1; k < records.size(); ++k) {
    ASSERT_TRUE(e.ParseFromString(records[k]));
    EXPECT_GT(e.step(), last) << "record " << k;
    EXPECT_LE(e.step(), 100);
    EXPECT_EQ(e.summary().value(0).simple_value(), static_cast<float>(e.step())) << "record " << k;
    last = e.step();
  }
}

}  // namespace
}  // namespace rdvo::tensorboard
