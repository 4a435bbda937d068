#pragma once
// Summary statistics of timing samples, shared by the benchmark harnesses.

#include <algorithm>
#include <cstddef>
#include <vector>

namespace terrafe::bench {

// The median (mean of the two middle values for an even count); 0 for no samples.
inline double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace terrafe::bench
