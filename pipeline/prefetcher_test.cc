#include "pipeline/prefetcher.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <string>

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

TEST(PrefetchQueueTest, BoundedAhead) {
  std::atomic<int64_t> produced{0};
  PrefetchQueue<int64_t> queue(
      [&](int64_t k) {
        produced++;
        return k;
      },
      -1, 2);
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  // Two items buffered, at most one more in flight, none consumed.
  EXPECT_EQ(queue.buffered(), 2u);
  EXPECT_LE(produced.load(), 3);
  EXPECT_EQ(*queue.Next(), 0);
  EXPECT_EQ(*queue.Next(), 1);
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_LE(produced.load(), 5);
  EXPECT_EQ(*queue.Next(), 2);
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

TEST(PrefetchQueueTest, StopWakesABlockedProducerAndConsumer) {
  auto queue = std::make_unique<PrefetchQueue<int>>(
      [](int64_t k) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
        return static_cast<int>(k);
      },
      -1, 1);
  EXPECT_EQ(*queue->Next(), 0);
  const auto t0 = std::chrono::steady_clock::now();
  queue->Stop();
  EXPECT_FALSE(queue->Next().has_value());
  queue.reset();
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 2.0);
}

TEST(PrefetchQueueTest, RejectsBadArguments) {
  EXPECT_THROW(PrefetchQueue<int>(nullptr, 1, 1), std::invalid_argument);
  EXPECT_THROW(PrefetchQueue<int>([](int64_t) { return 0; }, 1, 0), std::invalid_argument);
}

}  // namespace
}  // namespace rdvo::pipeline
