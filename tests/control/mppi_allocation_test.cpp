// Proves that Mppi::Step allocates nothing after warm-up (Drake's LimitMalloc idea), with
// the counting allocator of allocation_counter.h (defined in rollout_engine_alloc_test.cpp).
#include <limits>
#include <vector>

#include <gtest/gtest.h>

#include "allocation_counter.h"
#include "terrafe/control/mppi.h"
#include "terrafe/control/rollout_models.h"

namespace terrafe::control {
namespace {

TEST(MppiAllocation, StepDoesNotAllocateAfterWarmUp) {
  UnicycleRollout model;
  MppiOptions options;
  options.num_samples = 300;
  options.horizon = 40;
  options.num_iterations = 2;
  Mppi mppi(options, &model, CriticSet::FromJson(CriticSet::DefaultConfig()));
  PlanningScene scene;
  scene.waypoints = {{10.0, 0.0, 1.0}, {10.0, 10.0, 1.0}, {0.0, 10.0, 1.0}};
  scene.trees = {{5.0, 0.5, 0.3}, {8.0, 6.0, 0.4}, {3.0, 9.0, 0.2}};
  mppi.SetScene(scene);
  StateArray x{0, 0, 0, 0, 0, 0};
  mppi.Step(x);  // warm-up
  terrafe::testing::StartCountingAllocations();
  for (int i = 0; i < 20; ++i) {
    const MppiStepInfo info = mppi.Step(x);
    x[kPx] += 0.1 * info.command[0];
    mppi.SetNextWaypoint(i / 10);
  }
  // The failure path (safe stop) must not allocate either.
  x[kPx] = std::numeric_limits<double>::quiet_NaN();
  const MppiStepInfo stop = mppi.Step(x);
  const auto counts = terrafe::testing::StopCountingAllocations();
  EXPECT_EQ(stop.status, MppiStatus::kSafeStop);
  EXPECT_EQ(counts.total, 0) << "Mppi::Step allocated " << counts.total << " times in 21 steps (other "
                             << counts.other << ")";
  // The counter works.
  terrafe::testing::StartCountingAllocations();
  {
    volatile std::size_t n = 64;
    std::vector<char> v(n);
    asm volatile("" : : "r"(v.data()) : "memory");
  }
  EXPECT_GT(terrafe::testing::StopCountingAllocations().total, 0);
}

}  // namespace
}  // namespace terrafe::control
