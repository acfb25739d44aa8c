// Background prefetching: one producer thread fills a bounded queue; the consumer pops in order.
//
// PrefetchQueue<T> calls produce(k) for k = 0, 1, ..., count - 1 (count < 0: unbounded) on its own
// thread and keeps at most `capacity` finished items ahead of the consumer. Next() returns the items
// in k order and std::nullopt after the last one; an exception thrown by produce(k) is rethrown by
// the Next() call that would have returned item k (items before it are delivered first). The
// destructor (or Stop()) wakes and joins the thread; a produce call in flight is allowed to finish.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <thread>
#include <utility>

namespace rdvo::pipeline {

template <typename T>
class PrefetchQueue {
 public:
  using Producer = std::function<T(int64_t k)>;

  PrefetchQueue(Producer produce, int64_t count, size_t capacity = 2)
      : produce_(std::move(produce)), count_(count), capacity_(capacity) {
    if (!produce_) throw std::invalid_argument("PrefetchQueue: no producer");
    if (capacity_ < 1) throw std::invalid_argument("PrefetchQueue: capacity must be >= 1");
    thread_ = std::thread([this] { Run(); });
  }
  ~PrefetchQueue() { Stop(); }
  PrefetchQueue(const PrefetchQueue&) = delete;
  PrefetchQueue& operator=(const PrefetchQueue&) = delete;

  // Blocks until the next item is ready; nullopt at the end and after Stop().
  std::optional<T> Next() {
    std::unique_lock<std::mutex> lock(mutex_);
    ready_.wait(lock, [&] { return !queue_.empty() || error_ || done_ || stop_; });
    if (stop_) return std::nullopt;
    if (!queue_.empty()) {
      std::optional<T> item(std::move(queue_.front()));
      queue_.pop_front();
      space_.notify_one();
      return item;
    }
    if (error_) {
      std::exception_ptr e = error_;
      error_ = nullptr;
      done_ = true;  // the producer stopped at the failing item
      std::rethrow_exception(e);
    }
    return std::nullopt;
  }

  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stop_ = true;
    }
    space_.notify_all();
    ready_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

  // Items produced but not yet consumed.
  size_t buffered() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return queue_.size();
  }

 private:
  void Run() {
    for (int64_t k = 0; count_ < 0 || k < count_; ++k) {
      {
        std::unique_lock<std::mutex> lock(mutex_);
        space_.wait(lock, [&] { return queue_.size() < capacity_ || stop_; });
        if (stop_) return;
      }
      try {
        T item = produce_(k);
        std::lock_guard<std::mutex> lock(mutex_);
        queue_.push_back(std::move(item));
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex_);
        error_ = std::current_exception();
        ready_.notify_all();
        return;
      }
      ready_.notify_one();
    }
    std::lock_guard<std::mutex> lock(mutex_);
    done_ = true;
    ready_.notify_all();
  }

  Producer produce_;
  int64_t count_;
  size_t capacity_;
  mutable std::mutex mutex_;
  std::condition_variable ready_, space_;
  std::deque<T> queue_;
  std::exception_ptr error_;
  bool done_ = false, stop_ = false;
  std::thread thread_;
};

}  // namespace rdvo::pipeline
