#include "terrafe/core/statistics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace terrafe {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool HasNaN(std::span<const double> values) {
  return std::any_of(values.begin(), values.end(), [](double v) { return std::isnan(v); });
}

// NaN breaks the order, so a sorted check is meaningful only without it.
void CheckSorted(std::span<const double> sorted, const char* what) {
  if (HasNaN(sorted)) return;
  const auto it = std::is_sorted_until(sorted.begin(), sorted.end());
  if (it != sorted.end()) {
    throw std::invalid_argument(std::string(what) + ": values are not sorted ascending (value " +
                                std::to_string(it - sorted.begin()) + " is below the one before it)");
  }
}

double SortedQuantile(std::span<const double> sorted, double q) {
  if (sorted.empty() || HasNaN(sorted)) return kNaN;
  const double pos = q * static_cast<double>(sorted.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const std::size_t hi = std::min(lo + 1, sorted.size() - 1);
  const double a = sorted[lo], b = sorted[hi], f = pos - static_cast<double>(lo);
  if (f == 0.0 || a == b) return a;  // no inf − inf
  return a + f * (b - a);
}

double SortedMedian(std::span<const double> sorted) {
  const std::size_t n = sorted.size();
  if (n == 0 || HasNaN(sorted)) return kNaN;
  return n % 2 == 1 ? sorted[n / 2] : 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]);
}

void CheckLevel(double q) {
  if (!(q >= 0.0 && q <= 1.0)) throw std::invalid_argument("Quantile: q = " + std::to_string(q) + " is not in [0, 1]");
}

}  // namespace

double Quantile(std::vector<double> values, double q) {
  CheckLevel(q);
  if (HasNaN(values)) return kNaN;
  std::sort(values.begin(), values.end());
  return SortedQuantile(values, q);
}

double QuantileOfSorted(std::span<const double> sorted, double q) {
  CheckLevel(q);
  CheckSorted(sorted, "QuantileOfSorted");
  return SortedQuantile(sorted, q);
}

double Median(std::vector<double> values) {
  if (HasNaN(values)) return kNaN;
  std::sort(values.begin(), values.end());
  return SortedMedian(values);
}

double MedianOfSorted(std::span<const double> sorted) {
  CheckSorted(sorted, "MedianOfSorted");
  return SortedMedian(sorted);
}

}  // namespace terrafe
