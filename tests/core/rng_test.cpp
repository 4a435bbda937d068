#include "terrafe/core/rng.h"
#include "terrafe/core/shuffle.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <random>
#include <vector>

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

// The first values for seed 42 on this implementation: any standard library, any
// compiler must give these exact doubles (issue 12 D.24: std::normal_distribution
// differs between libstdc++, libc++ and MSVC). A change here changes every seeded run.
TEST(Rng, SeededValuesArePinnedExactly) {
  Rng normal(42);
  const double normals[] = {0x1.79b376fdf3ca5p+0,  0x1.dda8fe97b98d3p-1,  -0x1.3360965ed6d68p+1,
                            -0x1.1e1317eddb873p-1, -0x1.0267834b71b6ep+0, -0x1.28f4f2691ff77p+1};
  for (double expected : normals) EXPECT_EQ(normal.Normal(), expected);
  Rng uniform(42);
  const double uniforms[] = {0x1.1e0c5b02ab5dp-3, 0x1.f04ac971d9e1ep-1, 0x1.f0bd856c1255cp-1, 0x1.fd4e08fee901p-3};
  for (double expected : uniforms) EXPECT_EQ(uniform.Uniform(), expected);
  Rng integers(7);
  for (long expected : {1, -1, 8, 5, 7, -1}) EXPECT_EQ(integers.UniformInt(-3, 9), expected);
}

// The recipes themselves, from the standard-specified std::mt19937_64 outputs.
TEST(Rng, UniformIsTheTop53BitsOfTheEngineAndNormalIsThePolarMethod) {
  Rng rng(123);
  std::mt19937_64 engine = rng.engine();  // a copy of the same state
  for (int i = 0; i < 1000; ++i) {
    const double expected = static_cast<double>(engine() >> 11) * 0x1.0p-53;
    ASSERT_EQ(rng.Uniform(), expected);
  }
  EXPECT_EQ(rng.Uniform(-2.0, 6.0), -2.0 + 8.0 * (static_cast<double>(engine() >> 11) * 0x1.0p-53));
  // Marsaglia's polar method with the C library's log: the same pairs to within 2e-15
  // (terrafe's own logarithm is a fixed series, not libm's).
  Rng polar(9);
  std::mt19937_64 e = polar.engine();
  const auto unit = [&e] { return static_cast<double>(e() >> 11) * 0x1.0p-53; };
  for (int pair = 0; pair < 20000; ++pair) {
    double u = 0, v = 0, s = 0;
    do {
      u = 2.0 * unit() - 1.0;
      v = 2.0 * unit() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double scale = std::sqrt(-2.0 * std::log(s) / s);
    const double z0 = polar.Normal(), z1 = polar.Normal();
    ASSERT_NEAR(z0, u * scale, 2e-15 * std::abs(u * scale) + 1e-300) << pair;
    ASSERT_NEAR(z1, v * scale, 2e-15 * std::abs(v * scale) + 1e-300) << pair;
  }
}

TEST(Rng, UniformIntCoversItsRangeWithoutBias) {
  Rng rng(3);
  std::vector<int> counts(13, 0);
  constexpr int kN = 130000;
  for (int i = 0; i < kN; ++i) {
    const auto v = rng.UniformInt(-3, 9);
    ASSERT_GE(v, -3);
    ASSERT_LE(v, 9);
    ++counts[static_cast<std::size_t>(v + 3)];
  }
  for (int c : counts) EXPECT_NEAR(c, kN / 13, 5 * std::sqrt(kN / 13.0));  // 5 sigma
  EXPECT_EQ(rng.UniformInt(5, 5), 5);
  // The full 64-bit range does not divide by zero.
  const auto full = rng.UniformInt(INT64_MIN, INT64_MAX);
  (void)full;
}

TEST(Rng, NormalTailsAndQuantilesAreRight) {
  Rng rng(11);
  constexpr int kN = 400000;
  int below_minus_1 = 0, beyond_3 = 0;
  for (int i = 0; i < kN; ++i) {
    const double z = rng.Normal();
    below_minus_1 += z < -1.0;
    beyond_3 += std::abs(z) > 3.0;
  }
  // P(Z < −1) = 0.158655, P(|Z| > 3) = 0.0026998; 5 sigma of the binomial counts.
  EXPECT_NEAR(below_minus_1, 0.158655 * kN, 5 * std::sqrt(0.158655 * 0.841345 * kN));
  EXPECT_NEAR(beyond_3, 0.0026998 * kN, 5 * std::sqrt(0.0026998 * kN));
}

}  // namespace
// Shuffle is Fisher–Yates with one engine output modulo the remaining length per swap,
// so a seeded shuffle is the same with every standard library (std::shuffle is not).
TEST(Rng, ShuffleIsFisherYatesOverTheEngineOutputs) {
  std::vector<int> shuffled(10);
  std::iota(shuffled.begin(), shuffled.end(), 0);
  Rng rng(7);
  Shuffle(shuffled.begin(), shuffled.end(), rng);
  std::vector<int> expected(10);
  std::iota(expected.begin(), expected.end(), 0);
  std::mt19937_64 engine(Rng(7).engine());
  for (std::uint64_t i = 10; i > 1; --i) std::swap(expected[i - 1], expected[engine() % i]);
  EXPECT_EQ(shuffled, expected);
  std::vector<int> sorted = shuffled;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(sorted, (std::vector<int>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9}));
  EXPECT_NE(shuffled, sorted);
}

}  // namespace terrafe
