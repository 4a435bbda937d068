#include "terrafe/sim/friction.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "terrafe/sim/terrain.h"

namespace terrafe::sim {
namespace {

std::vector<FrictionCurve> Curves() {
  const TerrainParams pavement = Pavement();
  const TerrainParams ice = Ice();
  FrictionCurve rising_asymptote{0.3, 0.5, 0.9, 0.8, 2.0};  // asymptote above the extremum
  return {pavement.forward, pavement.sideways, ice.forward, ice.sideways, rising_asymptote};
}

constexpr double kH = 1e-5;  // ~eps^(1/3)

double CentralSlope(const FrictionCurve& c, double s) { return (c.Evaluate(s + kH) - c.Evaluate(s - kH)) / (2 * kH); }

TEST(FrictionCurve, PassesThroughOriginExtremumAndAsymptote) {
  for (const auto& c : Curves()) {
    EXPECT_EQ(c.Evaluate(0.0), 0.0);
    EXPECT_NEAR(c.Evaluate(c.extremum_slip), c.stiffness * c.extremum_value, 1e-12);
    EXPECT_NEAR(c.Evaluate(c.asymptote_slip), c.stiffness * c.asymptote_value, 1e-12);
  }
}

TEST(FrictionCurve, ContinuousAtTheKnots) {
  for (const auto& c : Curves()) {
    for (double knot : {c.extremum_slip, c.asymptote_slip}) {
      EXPECT_NEAR(c.Evaluate(knot - 1e-9), c.Evaluate(knot + 1e-9), 1e-7) << "knot " << knot;
    }
  }
}

TEST(FrictionCurve, ZeroSlopeAtExtremumAndAsymptote) {
  for (const auto& c : Curves()) {
    const double scale = c.stiffness * std::max(c.extremum_value, c.asymptote_value);
    // One-sided finite differences on both sides of each knot.
    for (double knot : {c.extremum_slip, c.asymptote_slip}) {
      const double left = (c.Evaluate(knot) - c.Evaluate(knot - kH)) / kH;
      const double right = (c.Evaluate(knot + kH) - c.Evaluate(knot)) / kH;
      EXPECT_NEAR(left, 0.0, 1e-3 * scale) << "knot " << knot;
      EXPECT_NEAR(right, 0.0, 1e-3 * scale) << "knot " << knot;
      double slope = 1.0;
      c.Evaluate(knot, &slope);
      EXPECT_NEAR(slope, 0.0, 1e-9);
    }
  }
}

TEST(FrictionCurve, FlatBeyondTheAsymptote) {
  for (const auto& c : Curves()) {
    const double va = c.stiffness * c.asymptote_value;
    for (double s : {c.asymptote_slip + 1e-3, 1.5 * c.asymptote_slip, 10.0, 1e6}) {
      EXPECT_DOUBLE_EQ(c.Evaluate(s), va);
      EXPECT_DOUBLE_EQ(c.Evaluate(-s), -va);
    }
  }
}

TEST(FrictionCurve, StiffnessScalesBothValues) {
  for (auto c : Curves()) {
    FrictionCurve doubled = c;
    doubled.stiffness = 2.0 * c.stiffness;
    for (double s = -2.0; s <= 2.0; s += 0.01) EXPECT_NEAR(doubled.Evaluate(s), 2.0 * c.Evaluate(s), 1e-12);
    doubled.stiffness = 0.0;
    EXPECT_EQ(doubled.Evaluate(0.3), 0.0);
  }
}

TEST(FrictionCurve, OddSymmetric) {
  for (const auto& c : Curves()) {
    for (double s = 0.0; s <= 2.0; s += 0.0137) EXPECT_EQ(c.Evaluate(-s), -c.Evaluate(s));
  }
}

TEST(FrictionCurve, MonotoneRiseWithPositiveInitialSlope) {
  for (const auto& c : Curves()) {
    double previous = 0.0;
    for (int i = 1; i <= 1000; ++i) {
      const double v = c.Evaluate(c.extremum_slip * i / 1000.0);
      EXPECT_GT(v, previous) << "at " << c.extremum_slip * i / 1000.0;
      previous = v;
    }
    const double initial = 3.0 * c.stiffness * c.extremum_value / c.extremum_slip;
    EXPECT_NEAR(CentralSlope(c, 0.0), initial, 1e-3 * initial);
  }
}

TEST(FrictionCurve, FallIsMonotoneBetweenTheKnots) {
  const FrictionCurve c = Pavement().forward;
  double previous = c.Evaluate(c.extremum_slip);
  for (double s = c.extremum_slip + 0.001; s <= c.asymptote_slip; s += 0.001) {
    EXPECT_LE(c.Evaluate(s), previous + 1e-15);
    previous = c.Evaluate(s);
  }
}

TEST(FrictionCurve, AnalyticSlopeMatchesFiniteDifferences) {
  for (const auto& c : Curves()) {
    for (double s = -1.5; s <= 1.5; s += 0.0173) {
      double slope = 0.0;
      c.Evaluate(s, &slope);
      EXPECT_NEAR(slope, CentralSlope(c, s), 1e-5 * (1 + std::abs(slope))) << "slip " << s;
    }
  }
}

TEST(FrictionCurve, ValidationNamesTheField) {
  FrictionCurve c;
  std::string error;
  EXPECT_TRUE(c.IsValid(&error));
  c.asymptote_slip = 0.1;  // below the extremum
  c.stiffness = -1;
  EXPECT_FALSE(c.IsValid("ice.forward", &error));
  EXPECT_NE(error.find("ice.forward.asymptote_slip = 0.1"), std::string::npos) << error;
  EXPECT_NE(error.find("ice.forward.stiffness = -1"), std::string::npos) << error;
}

}  // namespace
}  // namespace terrafe::sim
