// TensorBoard event files written without TensorFlow: Event messages of rdvo's own event.proto (the
// field numbers of TensorBoard's), serialised with Debian's protobuf library and framed as TFRecords:
//
//   uint64 length (little endian) | uint32 masked CRC-32C of those 8 bytes | payload | uint32 masked
//   CRC-32C of the payload           (masks: tensorboard/crc32c.h; integers little endian)
//
// The first record of a file is an Event with file_version "brain.Event:2"; TensorBoard reads every
// file named events.out.tfevents.* in a folder and merges them by step.
//
// SummaryWriter never slows the caller down: Add*() builds the message and queues it; a background
// thread serialises, PNG-encodes images and appends one write(2) per record, so a live TensorBoard sees
// every event as soon as it is queued and written (no user-space buffering). A failed write (full disk,
// a vanished folder) never throws into the caller: the record cut short is taken back, the error is
// reported once through SummaryWriterOptions::warn and error(), and nothing more is written to the
// file. While the queue is full (a stalled file system) new events are dropped, reported once the
// same way; writing goes on when the file system catches up.
#pragma once

#include <opencv2/core.hpp>

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <utility>
#include <vector>

namespace rdvo::tensorboard {

class Event;  // event.proto

// One record in TFRecord framing (see above).
std::string FrameRecord(std::string_view payload);

// "events.out.tfevents.<unix_seconds>.<hostname>", the name TensorBoard (and TensorFlow) give these files.
std::string EventFileName(int64_t unix_seconds, const std::string& hostname);

struct SummaryWriterOptions {
  // Events queued for the writer thread at most; further ones are dropped until it catches up.
  size_t max_pending = 512;
  // Receives the first problem, once (a failed open or write, a dropped event); default: glog WARNING.
  // Called from the writer thread or from Add*(); must not call back into the writer.
  std::function<void(const std::string&)> warn;

  void Check() const;  // max_pending >= 1
};

class SummaryWriter {
 public:
  // Appends events to `path` (created if missing), starting with the file_version record. A file that
  // cannot be opened is reported like a failed write: no exception, nothing written.
  explicit SummaryWriter(const std::string& path, SummaryWriterOptions options = {});
  // A new file in `dir` (which must exist), named EventFileName(now, this host); ".1", ".2", ... appended
  // when a file of that name exists (a resume within the same second).
  static std::unique_ptr<SummaryWriter> Create(const std::string& dir, SummaryWriterOptions options = {});
  // Writes everything queued, then closes the file.
  ~SummaryWriter();
  SummaryWriter(const SummaryWriter&) = delete;
  SummaryWriter& operator=(const SummaryWriter&) = delete;

  const std::string& path() const { return path_; }

  // One event at `step` holding one simple_value (float) per (tag, value).
  void AddScalars(int64_t step, const std::vector<std::pair<std::string, double>>& values);
  // One event at `step` with `image` (CV_8UC3 BGR as OpenCV holds colour, or CV_8UC1 grey), PNG-encoded
  // on the writer thread. The image is copied.
  void AddImage(int64_t step, const std::string& tag, const cv::Mat& image);
  // A SessionLog START at `step`: TensorBoard then drops the events of older files whose step is >=
  // `step` (what a resumed run has redone since its checkpoint).
  void AddSessionStart(int64_t step);

  // Blocks until every event queued before the call is written (or dropped after an error).
  void Flush();
  // The first error, "" while there is none. After one, nothing more is written.
  std::string error() const;
  // Events written to the file (the file_version record included).
  int64_t written() const;
  // Events dropped because the queue was full.
  int64_t dropped() const;

 private:
  struct Pending;
  void Enqueue(std::unique_ptr<Pending> p);
  void Loop();
  void Write(const Pending& p);
  void Fail(const std::string& message);  // with mutex_ held
  void Warn(const std::string& message);  // the first problem only; with mutex_ held

  std::string path_;
  SummaryWriterOptions options_;
  int fd_ = -1;
  int64_t file_size_ = 0;  // where the next record starts (a record cut short is truncated back to it)
  mutable std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::deque<std::unique_ptr<Pending>> queue_;
  int64_t queued_ = 0, finished_ = 0, written_ = 0, dropped_ = 0;
  bool warned_ = false;
  bool stop_ = false;
  std::string error_;
  std::thread thread_;
};

}  // namespace rdvo::tensorboard
