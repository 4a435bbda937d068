#pragma once
// A fork-join thread pool: ParallelFor(n, task) runs task(0) … task(n − 1) over the pool's
// threads and the calling thread and returns when all have finished. The threads start once
// (construction) and sleep between calls, so a control loop does not create threads per call.
// Used by the rollout engine (one task per sample block) and the simulator oracle.
// ParallelFor allocates nothing; one call at a time per pool (calls from several threads
// are serialised). The first exception a task throws is rethrown to the caller once every
// task has finished.

#include <condition_variable>
#include <cstdint>
#include <exception>
#include <mutex>
#include <thread>
#include <type_traits>
#include <vector>

namespace terrafe {

class ThreadPool {
 public:
  // num_threads >= 1: the calling thread plus num_threads − 1 pool threads. Throws
  // std::invalid_argument when < 1.
  explicit ThreadPool(int num_threads);
  ~ThreadPool();
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;

  int num_threads() const { return static_cast<int>(threads_.size()) + 1; }

  // task: callable as task(int index). Tasks are taken in index order by whichever thread is free.
  template <typename Task>
  void ParallelFor(int num_tasks, Task&& task) {
    Dispatch(num_tasks, [](void* context, int i) { (*static_cast<std::remove_reference_t<Task>*>(context))(i); },
             static_cast<void*>(&task));
  }

 private:
  using Function = void (*)(void*, int);
  void Dispatch(int num_tasks, Function function, void* context);
  void WorkerLoop();
  void RunTasks();

  std::vector<std::thread> threads_;
  std::mutex call_mutex_;  // one ParallelFor at a time
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  std::uint64_t generation_ = 0;
  bool stopping_ = false;
  Function function_ = nullptr;
  void* context_ = nullptr;
  int num_tasks_ = 0;
  int next_task_ = 0;
  int unfinished_ = 0;
  std::exception_ptr error_;
};

}  // namespace terrafe
