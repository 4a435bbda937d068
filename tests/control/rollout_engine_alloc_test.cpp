// The rollout engine allocates nothing per Rollout() after warm-up, and the allocation
// counter (allocation_counter.h) that proves it. It observes the heap below operator new
// (which mppi_allocation_test.cpp replaces): the malloc family is interposed (forwarded
// to glibc), or, under AddressSanitizer, which owns malloc, its allocation hooks are used.
// Each allocation is attributed by its call stack: any frame inside libdnnl or libgomp.
#include <execinfo.h>
#include <gtest/gtest.h>
#include <link.h>

#include <atomic>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "allocation_counter.h"
#include "rollout_engine_test_util.h"
#include "terrafe/control/rollout_engine.h"

#if defined(__SANITIZE_ADDRESS__)
#define TERRAFE_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define TERRAFE_ASAN 1
#endif
#endif
#ifndef TERRAFE_ASAN
#define TERRAFE_ASAN 0
#endif

#if TERRAFE_ASAN
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, std::size_t),
                                                         void (*free_hook)(const volatile void*));
#endif

namespace terrafe::testing {
namespace {

struct Range {
  std::uintptr_t lo = 0, hi = 0;
};
constexpr int kMaxRanges = 16;
constexpr int kFrames = 16;
Range g_onednn[kMaxRanges], g_openmp[kMaxRanges];
int g_num_onednn = 0, g_num_openmp = 0;

std::atomic<bool> g_counting{false};
std::atomic<long> g_total{0}, g_onednn_count{0}, g_openmp_count{0}, g_other{0}, g_outstanding{0};
thread_local int t_depth = 0;  // > 0 while recording (backtrace itself may allocate)

bool In(const Range* ranges, int n, std::uintptr_t address) {
  for (int i = 0; i < n; ++i) {
    if (address >= ranges[i].lo && address < ranges[i].hi) return true;
  }
  return false;
}

void RecordAllocation() {
  if (!g_counting.load(std::memory_order_relaxed) || t_depth != 0) return;
  ++t_depth;
  void* frames[kFrames];
  const int n = backtrace(frames, kFrames);
  bool onednn = false, openmp = false;
  for (int i = 1; i < n; ++i) {
    const auto address = reinterpret_cast<std::uintptr_t>(frames[i]);
    onednn = onednn || In(g_onednn, g_num_onednn, address);
    openmp = openmp || In(g_openmp, g_num_openmp, address);
  }
  g_total.fetch_add(1, std::memory_order_relaxed);
  g_outstanding.fetch_add(1, std::memory_order_relaxed);
  (onednn ? g_onednn_count : openmp ? g_openmp_count : g_other).fetch_add(1, std::memory_order_relaxed);
  --t_depth;
}

void RecordFree() {
  if (g_counting.load(std::memory_order_relaxed) && t_depth == 0) {
    g_outstanding.fetch_sub(1, std::memory_order_relaxed);
  }
}

// Executable segments of the loaded libdnnl and libgomp.
int FindRanges(dl_phdr_info* info, std::size_t, void*) {
  const char* name = info->dlpi_name;
  if (name == nullptr) return 0;
  const bool onednn = std::strstr(name, "libdnnl") != nullptr;
  const bool openmp = std::strstr(name, "libgomp") != nullptr;
  if (!onednn && !openmp) return 0;
  for (int i = 0; i < info->dlpi_phnum; ++i) {
    const auto& ph = info->dlpi_phdr[i];
    if (ph.p_type != PT_LOAD || (ph.p_flags & PF_X) == 0) continue;
    const Range r{info->dlpi_addr + ph.p_vaddr, info->dlpi_addr + ph.p_vaddr + ph.p_memsz};
    if (onednn && g_num_onednn < kMaxRanges) g_onednn[g_num_onednn++] = r;
    if (openmp && g_num_openmp < kMaxRanges) g_openmp[g_num_openmp++] = r;
  }
  return 0;
}

#if TERRAFE_ASAN
void AsanMallocHook(const volatile void*, std::size_t) { RecordAllocation(); }
void AsanFreeHook(const volatile void*) { RecordFree(); }
#endif

}  // namespace

void StartCountingAllocations() {
  g_num_onednn = g_num_openmp = 0;
  dl_iterate_phdr(FindRanges, nullptr);
  {
    void* frames[4];
    backtrace(frames, 4);  // loads the unwinder before counting starts
  }
#if TERRAFE_ASAN
  static const bool installed = __sanitizer_install_malloc_and_free_hooks(AsanMallocHook, AsanFreeHook) != 0;
  (void)installed;
#endif
  g_total = g_onednn_count = g_openmp_count = g_other = g_outstanding = 0;
  g_counting.store(true, std::memory_order_seq_cst);
}

AllocationCounts StopCountingAllocations() {
  g_counting.store(false, std::memory_order_seq_cst);
  AllocationCounts c;
  c.total = g_total;
  c.onednn = g_onednn_count;
  c.openmp = g_openmp_count;
  c.other = g_other;
  c.outstanding = g_outstanding;
  return c;
}

}  // namespace terrafe::testing

#if !TERRAFE_ASAN
// The malloc family, forwarded to glibc's implementation.
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t size) {
  terrafe::testing::RecordAllocation();
  return __libc_malloc(size);
}
void* calloc(std::size_t n, std::size_t size) {
  terrafe::testing::RecordAllocation();
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t size) {
  terrafe::testing::RecordAllocation();
  if (p != nullptr) terrafe::testing::RecordFree();
  return __libc_realloc(p, size);
}
void free(void* p) {
  if (p != nullptr) terrafe::testing::RecordFree();
  __libc_free(p);
}
void* memalign(std::size_t alignment, std::size_t size) {
  terrafe::testing::RecordAllocation();
  return __libc_memalign(alignment, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) {
  terrafe::testing::RecordAllocation();
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) {
  if (alignment % sizeof(void*) != 0 || (alignment & (alignment - 1)) != 0) return EINVAL;
  terrafe::testing::RecordAllocation();
  void* p = __libc_memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
}  // extern "C"
#endif

// ---- the tests ------------------------------------------------------------------------------
namespace terrafe::control {
namespace {

using testing::AllocationCounts;

TEST(AllocationCounter, SeesAllocationsOutsideOneDnn) {
  // The pointers escape through asm so that the optimiser cannot elide the allocations.
  testing::StartCountingAllocations();
  auto* v = new std::vector<int>(1000);
  asm volatile("" : : "r"(v), "r"(v->data()) : "memory");
  void* m = std::malloc(64);
  asm volatile("" : : "r"(m) : "memory");
  const AllocationCounts c = testing::StopCountingAllocations();
  std::free(m);
  delete v;
  EXPECT_EQ(c.other, 3);  // the vector, its buffer, the malloc
  EXPECT_EQ(c.onednn, 0);
  EXPECT_EQ(c.outstanding, 3);
}

struct AllocCase {
  Precision precision;
  Threading threading;
};

class EngineAllocation : public ::testing::TestWithParam<AllocCase> {};

TEST_P(EngineAllocation, RolloutAllocatesNothingAfterWarmUp) {
  const models::BasisSet bases = test::RandomBasisSet(models::ModelConfig::PaperFunctionEncoder(), 7);
  RolloutEngineOptions options;
  options.precision = GetParam().precision;
  options.threading = GetParam().threading;
  options.num_threads = 2;
  options.max_samples = 256;
  NeuralRolloutEngine engine(bases, options);
  const std::vector<double> alpha = test::RandomCoefficients(8, 3);
  engine.SetCoefficients(alpha);
  constexpr int kSamples = 256, kHorizon = 10;
  const std::vector<float> controls = test::RandomControls(kSamples, kHorizon, 5);
  std::vector<float> states(static_cast<std::size_t>(kSamples) * (kHorizon + 1) * 6);
  const StateArray x0 = {1.0, -2.0, 0.3, 2.0, 0.1, 0.2};
  engine.Rollout(x0, controls, kSamples, kHorizon, 0.1f, states);  // warm-up
  engine.Rollout(x0, controls, kSamples, kHorizon, 0.1f, states);

  constexpr int kCalls = 3;
  testing::StartCountingAllocations();
  for (int i = 0; i < kCalls; ++i) engine.Rollout(x0, controls, kSamples, kHorizon, 0.1f, states);
  const AllocationCounts c = testing::StopCountingAllocations();

  // oneDNN's dnnl_primitive_execute() converts its argument array into a transient
  // std::unordered_map (freed before it returns); nothing else may allocate.
  const int workers = options.threading == Threading::kPartitionSamples ? engine.num_threads() : 1;
  const bool fused = engine.implementation_info().find("terrafe:avx512_fused") != std::string::npos;
  const long executes = static_cast<long>(kCalls) * kHorizon * 8 * 4 * (fused ? 2 : 3) * workers;
  std::printf(
      "[ alloc    ] %s/%s: %ld allocations in %d rollouts: other %ld, oneDNN %ld (%.2f per matmul "
      "execute), OpenMP %ld, outstanding %ld\n",
      ToString(options.precision).c_str(), options.threading == Threading::kPartitionSamples ? "partition" : "openmp",
      c.total, kCalls, c.other, c.onednn, static_cast<double>(c.onednn) / static_cast<double>(executes), c.openmp,
      c.outstanding);
  EXPECT_EQ(c.other, 0) << "terrafe or the standard library allocated inside Rollout()";
  EXPECT_EQ(c.openmp, 0);
  EXPECT_EQ(c.outstanding, 0) << "memory allocated inside Rollout() was not freed before it returned";
  EXPECT_LE(c.onednn, 8 * executes) << "oneDNN allocates more than its per-execute argument map";
}

// int8 only where the CPU has AVX-512 VNNI (elsewhere the engine refuses it).
std::vector<AllocCase> AllocCases() {
  std::vector<AllocCase> cases = {AllocCase{Precision::kFp32, Threading::kPartitionSamples},
                                  AllocCase{Precision::kBf16, Threading::kPartitionSamples}};
  if (__builtin_cpu_supports("avx512vnni") && __builtin_cpu_supports("avx512bw")) {
    cases.push_back(AllocCase{Precision::kInt8, Threading::kPartitionSamples});
  }
  return cases;
}

INSTANTIATE_TEST_SUITE_P(Modes, EngineAllocation, ::testing::ValuesIn(AllocCases()),
                         [](const auto& info) {
                           return ToString(info.param.precision) +
                                  (info.param.threading == Threading::kPartitionSamples ? "_partition" : "_openmp");
                         });

}  // namespace
}  // namespace terrafe::control
