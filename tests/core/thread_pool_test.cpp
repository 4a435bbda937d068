#include "terrafe/core/thread_pool.h"

#include <atomic>
#include <chrono>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace terrafe {
namespace {

TEST(ThreadPool, RunsEveryTaskExactlyOnceOverItsThreads) {
  ThreadPool pool(3);
  EXPECT_EQ(pool.num_threads(), 3);
  for (int n : {0, 1, 2, 3, 17}) {
    std::vector<std::atomic<int>> runs(static_cast<std::size_t>(n));
    pool.ParallelFor(n, [&](int i) { runs[static_cast<std::size_t>(i)].fetch_add(1); });
    for (int i = 0; i < n; ++i) EXPECT_EQ(runs[static_cast<std::size_t>(i)].load(), 1) << "n " << n << " task " << i;
  }
}

// The threads start once: repeated calls run on the same few threads, never new ones.
TEST(ThreadPool, ReusesItsThreadsAcrossCalls) {
  ThreadPool pool(2);
  std::mutex mutex;
  std::set<std::thread::id> ids;
  for (int call = 0; call < 50; ++call) {
    pool.ParallelFor(4, [&](int) {
      std::this_thread::sleep_for(std::chrono::microseconds(50));
      std::lock_guard<std::mutex> lock(mutex);
      ids.insert(std::this_thread::get_id());
    });
  }
  EXPECT_LE(ids.size(), 2u);
  EXPECT_TRUE(ids.count(std::this_thread::get_id()) == 1);  // the caller works too
}

TEST(ThreadPool, RethrowsTheFirstErrorAfterAllTasksFinished) {
  ThreadPool pool(2);
  std::atomic<int> finished{0};
  EXPECT_THROW(pool.ParallelFor(8,
                                [&](int i) {
                                  finished.fetch_add(1);
                                  if (i == 3) throw std::runtime_error("task 3");
                                }),
               std::runtime_error);
  EXPECT_EQ(finished.load(), 8);
  // Usable afterwards.
  std::atomic<int> again{0};
  pool.ParallelFor(5, [&](int) { again.fetch_add(1); });
  EXPECT_EQ(again.load(), 5);
  EXPECT_THROW(ThreadPool(0), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe
