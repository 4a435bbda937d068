#pragma once
// A seeded shuffle that is the same with every standard library (std::shuffle's
// algorithm is implementation-defined): Fisher–Yates over [first, last), each swap index
// one engine output modulo the remaining length.

#include <algorithm>
#include <cstddef>
#include <cstdint>

#include "terrafe/core/rng.h"

namespace terrafe {

template <typename RandomIt>
void Shuffle(RandomIt first, RandomIt last, Rng& rng) {
  for (auto i = static_cast<std::uint64_t>(last - first); i > 1; --i) {
    const auto j = rng.engine()() % i;
    std::iter_swap(first + static_cast<std::ptrdiff_t>(i - 1), first + static_cast<std::ptrdiff_t>(j));
  }
}

}  // namespace terrafe
