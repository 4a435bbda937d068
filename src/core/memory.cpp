#include "terrafe/core/memory.h"

#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>

namespace terrafe {
namespace {

constexpr std::uint64_t kMax = std::numeric_limits<std::uint64_t>::max();

// "MemAvailable:   23456789 kB" -> bytes; 0 when missing.
std::uint64_t MemInfoBytes(const char* key) {
  std::ifstream in("/proc/meminfo");
  std::string line;
  const std::string prefix = std::string(key) + ":";
  while (std::getline(in, line)) {
    if (line.rfind(prefix, 0) != 0) continue;
    std::istringstream fields(line.substr(prefix.size()));
    std::uint64_t kb = 0;
    if (fields >> kb) return SaturatingProduct({kb, 1024});
  }
  return 0;
}

// The first number in a one-line file, or 0 ("max", missing, unreadable).
std::uint64_t FileNumber(const char* path) {
  std::ifstream in(path);
  std::uint64_t value = 0;
  if (!(in >> value)) return 0;
  return value;
}

}  // namespace

std::uint64_t SaturatingProduct(std::initializer_list<std::uint64_t> factors) {
  std::uint64_t product = 1;
  for (std::uint64_t f : factors) {
    if (f == 0) return 0;
    product = product > kMax / f ? kMax : product * f;
  }
  return product;
}

std::uint64_t SaturatingSum(std::uint64_t a, std::uint64_t b) { return a > kMax - b ? kMax : a + b; }

std::uint64_t AvailableMemoryBytes() {
  std::uint64_t available = MemInfoBytes("MemAvailable");
  if (available == 0) {
    const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
    if (pages > 0 && page > 0) available = static_cast<std::uint64_t>(pages) * static_cast<std::uint64_t>(page);
  }
  const std::uint64_t limit = FileNumber("/sys/fs/cgroup/memory.max");
  if (limit > 0) {
    const std::uint64_t used = FileNumber("/sys/fs/cgroup/memory.current");
    const std::uint64_t left = limit > used ? limit - used : 0;
    available = available == 0 ? left : std::min(available, left);
  }
  return available;
}

std::string FormatBytes(std::uint64_t bytes) {
  static constexpr const char* kUnits[] = {"B", "kB", "MB", "GB", "TB", "PB", "EB"};
  double value = static_cast<double>(bytes);
  int unit = 0;
  while (value >= 1000.0 && unit < 6) {
    value /= 1000.0;
    ++unit;
  }
  char text[32];
  if (unit == 0) {
    std::snprintf(text, sizeof(text), "%llu B", static_cast<unsigned long long>(bytes));
  } else {
    std::snprintf(text, sizeof(text), value < 100.0 ? "%.1f %s" : "%.0f %s", value, kUnits[unit]);
  }
  return text;
}

void RequireMemory(std::uint64_t needed, std::string_view what, std::string_view detail, std::uint64_t available) {
  if (available == 0 || needed <= available) return;
  std::string message = std::string(what) + " needs " + FormatBytes(needed);
  if (!detail.empty()) message += " for " + std::string(detail);
  message += ", this machine has " + FormatBytes(available) + " available";
  throw InsufficientMemoryError(message);
}

}  // namespace terrafe
