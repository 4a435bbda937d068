#include "engine_threads.h"

#include <dlfcn.h>
#include <sched.h>

#include <algorithm>
#include <oneapi/dnnl/dnnl.hpp>
#include <thread>

namespace terrafe::control::detail {

OmpControl::OmpControl() {
#if DNNL_CPU_THREADING_RUNTIME == DNNL_RUNTIME_OMP
  set_ = reinterpret_cast<void (*)(int)>(dlsym(RTLD_DEFAULT, "omp_set_num_threads"));
  get_ = reinterpret_cast<int (*)()>(dlsym(RTLD_DEFAULT, "omp_get_max_threads"));
#endif
}

int AvailableCores() {
  cpu_set_t set;
  CPU_ZERO(&set);
  if (sched_getaffinity(0, sizeof(set), &set) == 0) return std::max(1, CPU_COUNT(&set));
  return std::max(1u, std::thread::hardware_concurrency());
}

}  // namespace terrafe::control::detail
