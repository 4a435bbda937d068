#include "terrafe/core/rng.h"

#include <gtest/gtest.h>

namespace terrafe {
namespace {

TEST(Rng, SameSeedSameStreamDifferentSeedDifferentStream) {
  Rng a(42), b(42), c(43);
  for (int i = 0; i < 100; ++i) {
    const double va = a.Normal();
    EXPECT_EQ(va, b.Normal());
    EXPECT_NE(va, c.Normal());
  }
}

TEST(Rng, ForkedStreamsAreReproducibleAndDistinct) {
  const Rng parent(5);
  Rng f1 = parent.Fork(1), f1_again = parent.Fork(1), f2 = parent.Fork(2);
  const double x = f1.Uniform();
  EXPECT_EQ(x, f1_again.Uniform());
  EXPECT_NE(x, f2.Uniform());
}

TEST(Rng, MomentsAreRight) {
  Rng rng(1);
  double sum = 0, sum_sq = 0;
  constexpr int kN = 200000;
  for (int i = 0; i < kN; ++i) {
    const double v = rng.Normal(2.0, 3.0);
    sum += v;
    sum_sq += v * v;
  }
  const double mean = sum / kN;
  const double var = sum_sq / kN - mean * mean;
  EXPECT_NEAR(mean, 2.0, 0.05);   // 5 sigma of the sample mean is 0.034
  EXPECT_NEAR(var, 9.0, 0.15);
}

}  // namespace
}  // namespace terrafe
