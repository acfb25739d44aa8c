#include "tensorboard/event_writer.h"

#include <fcntl.h>
#include <glog/logging.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include "tensorboard/crc32c.h"
#include "tensorboard/event.pb.h"

namespace rdvo::tensorboard {
namespace fs = std::filesystem;
namespace {

void PutLittleEndian(std::string* out, uint64_t v, int bytes) {
  for (int i = 0; i < bytes; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}

double WallTime() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string HostName() {
  char name[256] = {};
  if (::gethostname(name, sizeof(name) - 1) != 0 || name[0] == '\0') return "localhost";
  return name;
}

}  // namespace

// An event waiting for the writer thread; `image` (when not empty) becomes the PNG of the event's
// only summary value.
struct SummaryWriter::Pending {
  Event event;
  cv::Mat image;
};

std::string FrameRecord(std::string_view payload) {
  std::string out;
  out.reserve(payload.size() + 16);
  PutLittleEndian(&out, payload.size(), 8);
  PutLittleEndian(&out, MaskCrc(Crc32c(std::string_view(out.data(), 8))), 4);
  out.append(payload);
  PutLittleEndian(&out, MaskCrc(Crc32c(payload)), 4);
  return out;
}

std::string EventFileName(int64_t unix_seconds, const std::string& hostname) {
  return "events.out.tfevents." + std::to_string(unix_seconds) + "." + hostname;
}

void SummaryWriterOptions::Check() const {
  if (max_pending < 1) throw std::invalid_argument("SummaryWriterOptions: max_pending must be >= 1");
}

SummaryWriter::SummaryWriter(const std::string& path, SummaryWriterOptions options)
    : path_(path), options_(std::move(options)) {
  options_.Check();
  if (!options_.warn) options_.warn = [](const std::string& m) { LOG(WARNING) << m; };
  fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) {
    std::lock_guard<std::mutex> lock(mutex_);
    Fail(path_ + ": cannot open the TensorBoard event file: " + std::strerror(errno));
  } else {
    const off_t end = ::lseek(fd_, 0, SEEK_END);
    file_size_ = end > 0 ? end : 0;
  }
  thread_ = std::thread([this] { Loop(); });
  auto p = std::make_unique<Pending>();
  p->event.set_wall_time(WallTime());
  p->event.set_file_version("brain.Event:2");
  Enqueue(std::move(p));
}

std::unique_ptr<SummaryWriter> SummaryWriter::Create(const std::string& dir, SummaryWriterOptions options) {
  const int64_t now =
      std::chrono::duration_cast<std::chrono::seconds>(std::chrono::system_clock::now().time_since_epoch()).count();
  const std::string base = (fs::path(dir) / EventFileName(now, HostName())).string();
  std::string path = base;
  for (int k = 1; fs::exists(path); ++k) path = base + "." + std::to_string(k);
  return std::make_unique<SummaryWriter>(path, std::move(options));
}

SummaryWriter::~SummaryWriter() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  thread_.join();
  if (fd_ >= 0) ::close(fd_);
}

void SummaryWriter::AddScalars(int64_t step, const std::vector<std::pair<std::string, double>>& values) {
  if (values.empty()) return;
  auto p = std::make_unique<Pending>();
  p->event.set_wall_time(WallTime());
  p->event.set_step(step);
  for (const auto& [tag, v] : values) {
    auto* value = p->event.mutable_summary()->add_value();
    value->set_tag(tag);
    value->set_simple_value(static_cast<float>(v));
  }
  Enqueue(std::move(p));
}

void SummaryWriter::AddImage(int64_t step, const std::string& tag, const cv::Mat& image) {
  if (image.empty() || image.depth() != CV_8U || (image.channels() != 3 && image.channels() != 1))
    throw std::invalid_argument("SummaryWriter::AddImage: '" + tag + "' must be a non-empty 8-bit grey or BGR image");
  auto p = std::make_unique<Pending>();
  p->event.set_wall_time(WallTime());
  p->event.set_step(step);
  auto* value = p->event.mutable_summary()->add_value();
  value->set_tag(tag);
  auto* img = value->mutable_image();
  img->set_height(image.rows);
  img->set_width(image.cols);
  img->set_colorspace(image.channels());  // 1 grey, 3 RGB (PNG stores RGB; imencode reads BGR)
  p->image = image.clone();
  Enqueue(std::move(p));
}

void SummaryWriter::AddSessionStart(int64_t step) {
  auto p = std::make_unique<Pending>();
  p->event.set_wall_time(WallTime());
  p->event.set_step(step);
  p->event.mutable_session_log()->set_status(SessionLog::START);
  Enqueue(std::move(p));
}

void SummaryWriter::Enqueue(std::unique_ptr<Pending> p) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (!error_.empty()) return;
    if (queue_.size() >= options_.max_pending) {
      if (dropped_++ == 0)
        Warn(path_ + ": the TensorBoard writer fell " + std::to_string(queue_.size()) +
             " events behind (a stalled file system?); events are dropped until it catches up");
      return;
    }
    queue_.push_back(std::move(p));
    ++queued_;
  }
  wake_.notify_one();
}

void SummaryWriter::Flush() {
  std::unique_lock<std::mutex> lock(mutex_);
  const int64_t target = queued_;
  done_.wait(lock, [&] { return finished_ >= target; });
}

std::string SummaryWriter::error() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return error_;
}

int64_t SummaryWriter::written() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return written_;
}

int64_t SummaryWriter::dropped() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return dropped_;
}

void SummaryWriter::Warn(const std::string& message) {
  if (warned_) return;
  warned_ = true;
  options_.warn(message + " (training goes on; metrics.jsonl has every value)");
}

void SummaryWriter::Fail(const std::string& message) {
  if (!error_.empty()) return;
  error_ = message;
  queue_.clear();  // nothing more is written; what was queued counts as finished
  finished_ = queued_;
  done_.notify_all();
  Warn(message);
}

void SummaryWriter::Loop() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    wake_.wait(lock, [&] { return stop_ || !queue_.empty(); });
    if (queue_.empty()) return;  // stop_ and nothing left
    std::unique_ptr<Pending> p = std::move(queue_.front());
    queue_.pop_front();
    lock.unlock();
    Write(*p);
    lock.lock();
    if (error_.empty()) ++finished_;  // after an error Fail() has counted everything as finished
    done_.notify_all();
  }
}

void SummaryWriter::Write(const Pending& p) {
  Event event = p.event;
  if (!p.image.empty()) {
    std::vector<unsigned char> png;
    if (!cv::imencode(".png", p.image, png)) {
      std::lock_guard<std::mutex> lock(mutex_);
      Fail(path_ + ": cannot PNG-encode the image '" + event.summary().value(0).tag() + "'");
      return;
    }
    event.mutable_summary()->mutable_value(0)->mutable_image()->set_encoded_image_string(png.data(), png.size());
  }
  std::string payload;
  if (fd_ < 0 || !event.SerializeToString(&payload)) {
    std::lock_guard<std::mutex> lock(mutex_);
    Fail(path_ + ": cannot serialise a TensorBoard event");
    return;
  }
  const std::string record = FrameRecord(payload);
  size_t done = 0;
  int err = 0;
  while (done < record.size()) {
    const ssize_t n = ::write(fd_, record.data() + done, record.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) {
      err = n < 0 ? errno : ENOSPC;
      break;
    }
    done += static_cast<size_t>(n);
  }
  std::lock_guard<std::mutex> lock(mutex_);
  if (err != 0) {
    // A record cut short would end the file for every reader: take it back.
    if (done > 0 && ::ftruncate(fd_, file_size_) != 0) {
      // reported below either way
    }
    Fail(path_ + ": cannot write the TensorBoard event file: " + std::strerror(err));
    return;
  }
  file_size_ += static_cast<int64_t>(record.size());
  ++written_;
}

}  // namespace rdvo::tensorboard
