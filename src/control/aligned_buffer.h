#pragma once
// Zeroed, 64-byte aligned raw storage for the rollout engine's buffers (internal to
// terrafe::control), which oneDNN memory objects wrap.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <new>

namespace terrafe::control::detail {

// 64-byte aligned raw storage that oneDNN memory objects wrap.
struct FreeDeleter {
  void operator()(void* p) const { std::free(p); }
};
using AlignedBytes = std::unique_ptr<std::byte, FreeDeleter>;

inline std::uint64_t AlignedSize(std::uint64_t bytes) { return (std::max<std::uint64_t>(bytes, 1) + 63) / 64 * 64; }

inline AlignedBytes AllocateAligned(std::size_t bytes) {
  const std::size_t rounded = AlignedSize(bytes);
  void* p = std::aligned_alloc(64, rounded);
  if (p == nullptr) throw std::bad_alloc();
  std::memset(p, 0, rounded);
  return AlignedBytes(static_cast<std::byte*>(p));
}

}  // namespace terrafe::control::detail
