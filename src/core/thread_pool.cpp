#include "terrafe/core/thread_pool.h"

#include <stdexcept>
#include <string>

namespace terrafe {

ThreadPool::ThreadPool(int num_threads) {
  if (num_threads < 1) throw std::invalid_argument("ThreadPool: num_threads = " + std::to_string(num_threads) + ": must be >= 1");
  threads_.reserve(static_cast<std::size_t>(num_threads - 1));
  for (int i = 1; i < num_threads; ++i) threads_.emplace_back([this] { WorkerLoop(); });
}

ThreadPool::~ThreadPool() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
    ++generation_;
  }
  wake_.notify_all();
  for (std::thread& t : threads_) t.join();
}

// Takes tasks until none is left; the last one to finish wakes the caller.
void ThreadPool::RunTasks() {
  std::unique_lock<std::mutex> lock(mutex_);
  while (next_task_ < num_tasks_) {
    const int i = next_task_++;
    lock.unlock();
    try {
      function_(context_, i);
    } catch (...) {
      lock.lock();
      if (!error_) error_ = std::current_exception();
      lock.unlock();
    }
    lock.lock();
    if (--unfinished_ == 0) done_.notify_all();
  }
}

void ThreadPool::WorkerLoop() {
  std::uint64_t seen = 0;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mutex_);
      wake_.wait(lock, [&] { return generation_ != seen; });
      seen = generation_;
      if (stopping_) return;
    }
    RunTasks();
  }
}

void ThreadPool::Dispatch(int num_tasks, Function function, void* context) {
  if (num_tasks <= 0) return;
  std::lock_guard<std::mutex> call(call_mutex_);
  {
    std::lock_guard<std::mutex> lock(mutex_);
    function_ = function;
    context_ = context;
    num_tasks_ = num_tasks;
    next_task_ = 0;
    unfinished_ = num_tasks;
    error_ = nullptr;
    ++generation_;
  }
  if (num_tasks > 1) wake_.notify_all();
  RunTasks();
  std::exception_ptr error;
  {
    std::unique_lock<std::mutex> lock(mutex_);
    done_.wait(lock, [&] { return unfinished_ == 0; });
    error = error_;
    error_ = nullptr;
    num_tasks_ = 0;
  }
  if (error) std::rethrow_exception(error);
}

}  // namespace terrafe
