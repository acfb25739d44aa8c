#include "pipeline/prefetcher.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <condition_variable>
#include <future>
#include <mutex>
#include <string>
#include <thread>

namespace rdvo::pipeline {
namespace {

TEST(PrefetchQueueTest, DeliversInOrderThenEnds) {
  PrefetchQueue<int64_t> queue([](int64_t k) { return k * k; }, 50, 3);
  for (int64_t k = 0; k < 50; ++k) {
    auto item = queue.Next();
    ASSERT_TRUE(item.has_value()) << k;
    EXPECT_EQ(*item, k * k);
  }
  EXPECT_FALSE(queue.Next().has_value());
  EXPECT_FALSE(queue.Next().has_value());
}

// What the producer has done, as events the test waits on (no sleeps): calls counts produce() calls,
// consumed the items the test has taken; lead is the largest k - consumed seen at a produce(k) call.
struct ProducerLog {
  std::mutex mutex;
  std::condition_variable changed;
  int64_t calls = 0, consumed = 0, lead = 0;
  void Produced(int64_t k) {
    std::lock_guard<std::mutex> lock(mutex);
    lead = std::max(lead, k - consumed);
    calls = k + 1;
    changed.notify_all();
  }
  void WaitForCalls(int64_t n) {
    std::unique_lock<std::mutex> lock(mutex);
    changed.wait(lock, [&] { return calls >= n; });
  }
  void Consumed() {
    std::lock_guard<std::mutex> lock(mutex);
    ++consumed;
  }
};

TEST(PrefetchQueueTest, BoundedAhead) {
  ProducerLog log;
  PrefetchQueue<int64_t> queue(
      [&](int64_t k) {
        log.Produced(k);
        return k;
      },
      -1, 2);
  // It fills ahead with nothing consumed, refills after each item taken, and never runs more than the
  // capacity ahead: produce(k) waits for a free slot, so k < popped + 2 <= consumed + 1 + 2.
  log.WaitForCalls(2);
  for (int64_t k = 0; k < 6; ++k) {
    EXPECT_EQ(*queue.Next(), k);
    log.Consumed();
    log.WaitForCalls(k + 3);
  }
  std::lock_guard<std::mutex> lock(log.mutex);
  EXPECT_LE(log.lead, 2);
  // Destruction with an unbounded producer and a full queue must not hang.
}

TEST(PrefetchQueueTest, RethrowsTheProducersExceptionAfterEarlierItems) {
  PrefetchQueue<std::string> queue(
      [](int64_t k) -> std::string {
        if (k == 3) throw std::runtime_error("shard broken at item 3");
        return "item" + std::to_string(k);
      },
      10, 4);
  EXPECT_EQ(*queue.Next(), "item0");
  EXPECT_EQ(*queue.Next(), "item1");
  EXPECT_EQ(*queue.Next(), "item2");
  try {
    queue.Next();
    FAIL() << "expected the producer's exception";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "shard broken at item 3");
  }
  EXPECT_FALSE(queue.Next().has_value());
}

TEST(PrefetchQueueTest, StopWakesABlockedProducer) {
  ProducerLog log;
  auto queue = std::make_unique<PrefetchQueue<int>>(
      [&](int64_t k) {
        log.Produced(k);
        return static_cast<int>(k);
      },
      -1, 1);
  EXPECT_EQ(*queue->Next(), 0);
  log.WaitForCalls(2);  // item 1 is made; the producer now waits for space before item 2
  queue->Stop();        // returns only once the producer thread is joined
  EXPECT_FALSE(queue->Next().has_value());
  queue.reset();
}

TEST(PrefetchQueueTest, StopWakesABlockedConsumer) {
  // The producer is held inside produce(0), so a consumer's Next() blocks; Stop() from another thread
  // must wake it at once, before the held produce call finishes (which Stop() then waits for).
  std::promise<void> entered, release;
  std::shared_future<void> released = release.get_future().share();
  PrefetchQueue<int> queue(
      [&, released](int64_t k) {
        if (k == 0) {
          entered.set_value();
          released.wait();
        }
        return static_cast<int>(k);
      },
      -1, 1);
  entered.get_future().wait();
  auto consumer = std::async(std::launch::async, [&] { return queue.Next(); });
  std::thread stopper([&] { queue.Stop(); });
  EXPECT_FALSE(consumer.get().has_value());  // woken while produce(0) is still held
  release.set_value();
  stopper.join();
}

TEST(PrefetchQueueTest, RejectsBadArguments) {
  EXPECT_THROW(PrefetchQueue<int>(nullptr, 1, 1), std::invalid_argument);
  EXPECT_THROW(PrefetchQueue<int>([](int64_t) { return 0; }, 1, 0), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::pipeline
