#pragma once
// Memory checks before large allocations: a configuration that cannot fit (a huge K × T)
// is refused with the numbers, e.g.
//   "MPPI needs 31.4 GB for K×T = 5000000×100, this machine has 23.5 GB available"
// instead of ending in std::bad_alloc (or the OOM killer) half-way through a run.

#include <cstdint>
#include <initializer_list>
#include <string>
#include <string_view>

#include "terrafe/core/error.h"

namespace terrafe {

class InsufficientMemoryError : public Error {
 public:
  using Error::Error;
};

// Bytes this process may still allocate: /proc/meminfo's MemAvailable (else the physical
// memory), capped by the cgroup v2 limit (memory.max − memory.current) when there is one
// (containers, Slurm jobs). 0 when none of these can be read.
std::uint64_t AvailableMemoryBytes();

// "31.4 GB", "812 MB", "4.0 kB", "17 B" (decimal units).
std::string FormatBytes(std::uint64_t bytes);

// The product of the factors, saturating at UINT64_MAX instead of wrapping.
std::uint64_t SaturatingProduct(std::initializer_list<std::uint64_t> factors);
// a + b, saturating.
std::uint64_t SaturatingSum(std::uint64_t a, std::uint64_t b);

// Throws InsufficientMemoryError "<what> needs <needed>[ for <detail>], this machine has
// <available> available" when needed > available; available == 0 (unknown) never throws.
void RequireMemory(std::uint64_t needed, std::string_view what, std::string_view detail,
                   std::uint64_t available = AvailableMemoryBytes());

}  // namespace terrafe
