#include "terrafe/control/recovery.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "allocation_counter.h"
#include "terrafe/core/error.h"
#include "terrafe/experiments/navigation.h"

namespace terrafe::control {
namespace {

RecoveryOptions Options() {
  RecoveryOptions o;
  o.backoff_speed_mps = 0.6;
  o.backoff_time_s = 0.5;  // 5 steps at 10 Hz
  o.stuck_time_s = 1.0;    // 11 observations
  o.stuck_distance_m = 0.3;
  o.rate_limit_mps2 = 2.0;  // 0.2 m/s per step
  return o;
}

TEST(ContactRecovery, ContactAheadBacksOffRampedThenHandsBack) {
  ContactRecovery recovery(Options(), 0.1);
  CommandArray u{1.0, 0.4};
  const StateArray x{3.0, 1.0, 0.5, 0.0, 0.0, 0.0};
  // No contact, moving: MPPI keeps control.
  EXPECT_FALSE(recovery.Update(x, 0, u, &u));
  EXPECT_EQ(recovery.num_triggers(), 0);
  // Contact with a tree ahead: reverse, speed ramped down from 1.0 at 0.2 m/s per step.
  const double expected[] = {0.8, 0.6, 0.4, 0.2, 0.0};
  for (int i = 0; i < 5; ++i) {
    CommandArray out{};
    ASSERT_TRUE(recovery.Update(x, i == 0 ? 1 : 0, u, &out)) << i;
    EXPECT_NEAR(out[kVCmd], expected[i], 1e-12) << i;
    EXPECT_EQ(out[kWCmd], 0.0);
    EXPECT_EQ(recovery.finished(), i == 4);
    u = out;
  }
  EXPECT_EQ(recovery.num_triggers(), 1);
  EXPECT_EQ(recovery.last_reason(), "contact");
  EXPECT_FALSE(recovery.active());
  EXPECT_FALSE(recovery.Update(x, 0, u, &u));
  EXPECT_FALSE(recovery.finished());
}

TEST(ContactRecovery, ReachesTheBackoffSpeedAndDrivesAwayFromAnObstacleBehind) {
  RecoveryOptions o = Options();
  o.backoff_time_s = 1.0;
  ContactRecovery recovery(o, 0.1);
  const StateArray x{0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  CommandArray u{0.0, 0.0};
  CommandArray out{};
  ASSERT_TRUE(recovery.Update(x, -1, u, &out));  // tree behind: forwards
  EXPECT_NEAR(out[kVCmd], 0.2, 1e-12);
  for (int i = 0; i < 5; ++i) {
    u = out;
    ASSERT_TRUE(recovery.Update(x, -1, u, &out));
  }
  EXPECT_NEAR(out[kVCmd], 0.6, 1e-12);  // capped at the back-off speed
  // Touching something ahead now (it drove into another tree): reverses direction.
  u = out;
  ASSERT_TRUE(recovery.Update(x, 1, u, &out));
  EXPECT_NEAR(out[kVCmd], 0.4, 1e-12);
}

TEST(ContactRecovery, TriggersWhenStuckWithoutContactAndNotWhileMoving) {
  ContactRecovery recovery(Options(), 0.1);
  CommandArray u{0.5, 0.0};
  // Moving 0.1 m per step: never stuck.
  for (int i = 0; i < 30; ++i) EXPECT_FALSE(recovery.Update({0.1 * i, 0, 0, 1, 0, 0}, 0, u, &u)) << i;
  // Standing still (jitter of 1 cm): stuck once the 11-observation window is full of it.
  int triggered_at = -1;
  for (int i = 0; i < 30 && triggered_at < 0; ++i) {
    CommandArray out{};
    if (recovery.Update({3.0 + 0.01 * (i % 2), 0, 0, 0, 0, 0}, 0, u, &out)) {
      triggered_at = i;
      EXPECT_LT(out[kVCmd], u[kVCmd]);  // backing off (ramping towards −0.6)
    }
  }
  // The window (11 positions) still spans >= 0.3 m until its oldest entry is 2.8: after
  // 9 still positions (i = 8), the farthest is 3.0 − 2.8 = 0.2 m (at i = 7 it is 3.01 − 2.7).
  EXPECT_EQ(triggered_at, 8);
  EXPECT_EQ(recovery.last_reason(), "stuck");
}

// A NaN position is no observation of progress: with NaN odometry the distances compare
// false, which read as "stuck" and backed the robot off blind every window. Each NaN (and
// RestartStuckWindow) starts the window again; a full window of finite still positions
// still triggers, after exactly as many steps as from a fresh start.
TEST(ContactRecovery, NonFinitePositionsAndRestartsNeverCountAsStuck) {
  ContactRecovery recovery(Options(), 0.1);
  const CommandArray u{0.5, 0.0};
  CommandArray out{};
  const double nan = std::nan("");
  for (int i = 0; i < 100; ++i) {
    EXPECT_FALSE(recovery.Update({nan, 0, 0, nan, 0, 0}, 0, u, &out)) << i;
    EXPECT_FALSE(recovery.Update({0, std::numeric_limits<double>::infinity(), 0, 0, 0, 0}, 0, u, &out)) << i;
  }
  const auto still_until_triggered = [&] {
    for (int i = 0; i < 100; ++i) {
      if (recovery.Update({1.0, 2.0, 0, 0, 0, 0}, 0, u, &out)) return i;
    }
    return -1;
  };
  const int fresh = still_until_triggered();
  EXPECT_EQ(fresh, 10);  // the 11-observation window (1 s / 0.1 s + 1) full of one position
  EXPECT_EQ(recovery.last_reason(), "stuck");
  recovery.Reset();
  for (int i = 0; i < 8; ++i) EXPECT_FALSE(recovery.Update({1.0, 2.0, 0, 0, 0, 0}, 0, u, &out));
  EXPECT_FALSE(recovery.Update({nan, 2.0, 0, 0, 0, 0}, 0, u, &out));  // restarts the window
  EXPECT_EQ(still_until_triggered(), fresh);
  recovery.Reset();
  for (int i = 0; i < 8; ++i) EXPECT_FALSE(recovery.Update({1.0, 2.0, 0, 0, 0, 0}, 0, u, &out));
  recovery.RestartStuckWindow();
  EXPECT_EQ(still_until_triggered(), fresh);
  EXPECT_EQ(recovery.num_triggers(), 1);  // since the last Reset
}

TEST(ContactRecovery, DisabledNeverDrivesAndOptionsAreValidated) {
  RecoveryOptions o = Options();
  o.enabled = false;
  ContactRecovery recovery(o, 0.1);
  CommandArray u{0.0, 0.0};
  EXPECT_FALSE(recovery.Update({0, 0, 0, 0, 0, 0}, 1, u, &u));
  RecoveryOptions bad = Options();
  bad.backoff_speed_mps = 0.0;
  EXPECT_THROW(ContactRecovery(bad, 0.1), OptionsError);
  EXPECT_THROW(ContactRecovery(Options(), 0.0), OptionsError);
}

TEST(ContactRecovery, UpdateDoesNotAllocate) {
  ContactRecovery recovery(Options(), 0.1);
  CommandArray u{0.0, 0.0};
  terrafe::testing::StartCountingAllocations();
  for (int i = 0; i < 100; ++i) recovery.Update({0, 0, 0, 0, 0, 0}, i % 7 == 0 ? 1 : 0, u, &u);
  const auto counts = terrafe::testing::StopCountingAllocations();
  EXPECT_EQ(counts.total, 0);
}

TEST(ContactRecovery, NavigationDefaultsAreValidAndCheckTheRecovery) {
  experiments::NavigationOptions o;
  std::string error;
  EXPECT_TRUE(o.IsValid(&error)) << error;
  EXPECT_TRUE(o.recovery.enabled);
  EXPECT_EQ(o.mppi.num_samples, 256);
  EXPECT_EQ(o.mppi.horizon, 60);
  o.recovery.backoff_time_s = 0.0;
  EXPECT_FALSE(o.IsValid(&error));
  EXPECT_NE(error.find("recovery"), std::string::npos) << error;
  EXPECT_NE(error.find("backoff_time_s"), std::string::npos) << error;
}

}  // namespace
}  // namespace terrafe::control
