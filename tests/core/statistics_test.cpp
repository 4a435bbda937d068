#include "terrafe/core/statistics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace terrafe {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// Type 7 at q on n values sits at position q·(n − 1): these values are exact in binary.
TEST(Statistics, QuantileInterpolatesBetweenOrderStatistics) {
  const std::vector<double> v = {4.0, 1.0, 3.0, 2.0, 5.0};  // sorted: 1 2 3 4 5, positions 0..4
  EXPECT_EQ(Quantile(v, 0.0), 1.0);
  EXPECT_EQ(Quantile(v, 1.0), 5.0);
  EXPECT_EQ(Quantile(v, 0.5), 3.0);
  EXPECT_EQ(Quantile(v, 0.125), 1.5);  // position 0.5
  EXPECT_EQ(Quantile(v, 0.875), 4.5);  // position 3.5
  EXPECT_EQ(Quantile({2.0, 4.0}, 0.25), 2.5);
  EXPECT_EQ(Quantile({7.0}, 0.9), 7.0);
  // The same as NumPy's default: np.quantile([1, 2, 3, 4, 5, 6, 7, 8, 9, 10], 0.9) = 9.1.
  EXPECT_DOUBLE_EQ(Quantile({10, 9, 8, 7, 6, 5, 4, 3, 2, 1}, 0.9), 9.1);
  const std::vector<double> sorted = {1.0, 2.0, 3.0, 4.0, 5.0};
  for (double q : {0.0, 0.1, 0.37, 0.5, 0.99, 1.0}) EXPECT_EQ(QuantileOfSorted(sorted, q), Quantile(v, q)) << q;
}

TEST(Statistics, MedianIsTheMiddleOrTheMeanOfTheTwoMiddleValues) {
  EXPECT_EQ(Median({3.0, 1.0, 2.0}), 2.0);
  EXPECT_EQ(Median({4.0, 1.0, 3.0, 2.0}), 2.5);
  EXPECT_EQ(Median({-1.0}), -1.0);
  const std::vector<double> sorted = {1.0, 2.0, 3.0, 10.0};
  EXPECT_EQ(MedianOfSorted(sorted), 2.5);
  // Bit for bit the mean of the two middle values, as the tables printed before.
  const double a = 0.1, b = 0.7;
  EXPECT_EQ(Median({b, a}), 0.5 * (a + b));
}

// A diverged rollout's error is +inf: it pushes the quantiles above it to +inf, not NaN.
TEST(Statistics, InfinityIsOrderedAndNeverTurnsIntoNaN) {
  const std::vector<double> v = {1.0, kInf, 2.0, kInf};  // sorted: 1 2 inf inf
  EXPECT_EQ(Quantile(v, 0.0), 1.0);
  EXPECT_EQ(Quantile(v, 0.5), kInf);  // between 2 and inf
  EXPECT_EQ(Quantile(v, 1.0), kInf);  // between inf and inf
  EXPECT_EQ(Quantile(v, 1.0 / 3.0), 2.0);
  EXPECT_EQ(Median(v), kInf);
  EXPECT_EQ(Quantile({-kInf, 0.0}, 0.0), -kInf);
}

TEST(Statistics, EmptyOrNaNSamplesAreNaNAndBadArgumentsAreRefused) {
  EXPECT_TRUE(std::isnan(Quantile({}, 0.5)));
  EXPECT_TRUE(std::isnan(Median({})));
  EXPECT_TRUE(std::isnan(MedianOfSorted({})));
  EXPECT_THROW(Quantile({1.0, 2.0}, -0.1), std::invalid_argument);
  EXPECT_THROW(Quantile({1.0, 2.0}, 1.5), std::invalid_argument);
  EXPECT_THROW(Quantile({1.0, 2.0}, kNaN), std::invalid_argument);
  EXPECT_TRUE(std::isnan(Median({1.0, kNaN, 3.0})));
  EXPECT_TRUE(std::isnan(Quantile({1.0, kNaN, 3.0}, 0.0)));
  const std::vector<double> with_nan = {1.0, kNaN};
  EXPECT_TRUE(std::isnan(QuantileOfSorted(with_nan, 1.0)));
  const std::vector<double> unsorted = {1.0, 3.0, 2.0};
  try {
    QuantileOfSorted(unsorted, 0.5);
    FAIL() << "unsorted values were accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("value 2 is below"), std::string::npos) << e.what();
  }
  EXPECT_THROW(MedianOfSorted(unsorted), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe
