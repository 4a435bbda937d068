#pragma once
// Thread control of the rollout engine (internal to terrafe::control): the OpenMP thread
// count oneDNN's primitives run with, and the cores this process may use.

namespace terrafe::control::detail {

// OpenMP thread count of the calling thread. oneDNN (Debian: OpenMP runtime) splits each
// primitive over omp_get_max_threads() of the thread that executes it; libgomp is already
// loaded as oneDNN's dependency, so it is reached without linking OpenMP ourselves.
class OmpControl {
 public:
  OmpControl();
  int Get() const { return get_ != nullptr ? get_() : 1; }
  void Set(int n) const {
    if (set_ != nullptr) set_(n);
  }

 private:
  void (*set_)(int) = nullptr;
  int (*get_)() = nullptr;
};

// Restores the calling thread's OpenMP thread count on scope exit.
class ScopedOmpThreads {
 public:
  ScopedOmpThreads(const OmpControl& omp, int n) : omp_(omp), saved_(omp.Get()) {
    if (saved_ != n) omp_.Set(n);
  }
  ~ScopedOmpThreads() {
    if (omp_.Get() != saved_) omp_.Set(saved_);
  }
  ScopedOmpThreads(const ScopedOmpThreads&) = delete;
  ScopedOmpThreads& operator=(const ScopedOmpThreads&) = delete;

 private:
  const OmpControl& omp_;
  int saved_;
};

// Cores this process may run on (its affinity mask), at least 1.
int AvailableCores();

}  // namespace terrafe::control::detail
