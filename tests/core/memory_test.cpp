#include "terrafe/core/memory.h"

#include <cstdint>
#include <limits>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>

namespace terrafe {
namespace {

TEST(Memory, BytesAreFormattedInDecimalUnits) {
  EXPECT_EQ(FormatBytes(17), "17 B");
  EXPECT_EQ(FormatBytes(4'000), "4.0 kB");
  EXPECT_EQ(FormatBytes(812'000'000), "812 MB");
  EXPECT_EQ(FormatBytes(31'400'000'000), "31.4 GB");
  EXPECT_EQ(FormatBytes(48'000'000'000'000), "48.0 TB");
}

TEST(Memory, ProductsAndSumsSaturateInsteadOfWrapping) {
  constexpr auto kMax = std::numeric_limits<std::uint64_t>::max();
  EXPECT_EQ(SaturatingProduct({10, 5, 2, 8}), 800u);
  EXPECT_EQ(SaturatingProduct({1ull << 40, 1ull << 30}), kMax);
  EXPECT_EQ(SaturatingProduct({1ull << 40, 0, 1ull << 30}), 0u);
  EXPECT_EQ(SaturatingSum(kMax - 1, 5), kMax);
  EXPECT_EQ(SaturatingSum(2, 3), 5u);
}

TEST(Memory, RequireMemoryRefusesWithTheNumbers) {
  EXPECT_NO_THROW(RequireMemory(1000, "x", "", 1000));
  EXPECT_NO_THROW(RequireMemory(1u << 30, "x", "", 0));  // unknown: no check
  try {
    RequireMemory(31'400'000'000, "MPPI", "K×T = 5000000×100", 23'500'000'000);
    FAIL();
  } catch (const InsufficientMemoryError& e) {
    EXPECT_STREQ(e.what(), "MPPI needs 31.4 GB for K×T = 5000000×100, this machine has 23.5 GB available");
  }
}

TEST(Memory, AvailableMemoryIsReadAndBelowThePhysicalMemory) {
  const std::uint64_t available = AvailableMemoryBytes();
  const auto physical = static_cast<std::uint64_t>(::sysconf(_SC_PHYS_PAGES)) *
                        static_cast<std::uint64_t>(::sysconf(_SC_PAGESIZE));
  EXPECT_GT(available, 0u);
  EXPECT_LE(available, physical);
}

}  // namespace
}  // namespace terrafe
