#include "terrafe/control/savitzky_golay.h"

#include <cmath>
#include <stdexcept>

#include <gtest/gtest.h>

namespace terrafe::control {
namespace {

TEST(SavitzkyGolay, MatchesTheClassicalTable) {
  // Savitzky & Golay (1964): quadratic/cubic, 5 points: (-3, 12, 17, 12, -3) / 35.
  const auto c = SavitzkyGolayCoefficients(5, 2);
  const double expected[] = {-3, 12, 17, 12, -3};
  ASSERT_EQ(c.size(), 5u);
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(c[i], expected[i] / 35.0, 1e-14);
  // Cubic gives the same filter as quadratic for the centre value.
  const auto c3 = SavitzkyGolayCoefficients(5, 3);
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(c3[i], c[i], 1e-13);
  // Order 0: the moving average.
  for (double v : SavitzkyGolayCoefficients(7, 0)) EXPECT_NEAR(v, 1.0 / 7.0, 1e-15);
}

TEST(SavitzkyGolay, ReproducesPolynomialsUpToItsOrderExactly) {
  for (int window : {3, 5, 9, 11, 21}) {
    for (int order = 0; order < std::min(window, 6); ++order) {
      const auto c = SavitzkyGolayCoefficients(window, order);
      const int m = window / 2;
      double sum = 0.0;
      for (double v : c) sum += v;
      EXPECT_NEAR(sum, 1.0, 1e-12);
      // p(x) = Σ a_d (x − x0)^d for d <= order, sampled around x0 = 0.3 with unit spacing.
      for (int degree = 0; degree <= order; ++degree) {
        const auto p = [&](double x) {
          double y = 0.0;
          for (int d = 0; d <= degree; ++d) y += (1.0 + 0.5 * d) * std::pow(x - 0.3, d);
          return y;
        };
        const double centre = 2.0;
        double y = 0.0;
        for (int j = -m; j <= m; ++j) y += c[j + m] * p(centre + j);
        EXPECT_NEAR(y, p(centre), 1e-9 * std::max(1.0, std::abs(p(centre))))
            << "window " << window << " order " << order << " degree " << degree;
      }
    }
  }
}

TEST(SavitzkyGolay, RejectsBadArguments) {
  EXPECT_THROW(SavitzkyGolayCoefficients(4, 2), std::invalid_argument);
  EXPECT_THROW(SavitzkyGolayCoefficients(1, 0), std::invalid_argument);
  EXPECT_THROW(SavitzkyGolayCoefficients(5, 5), std::invalid_argument);
  EXPECT_THROW(SavitzkyGolayCoefficients(5, -1), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::control
