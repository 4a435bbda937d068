#pragma once
// Shared helper of the critic tests: one MPPI sample held at a constant state.

#include <vector>

#include "terrafe/control/critics.h"
#include "terrafe/core/types.h"

namespace terrafe::control::test {

// One sample of T steps at constant states (the same state at every step), zero controls
// and cost, viewed as CriticData.
struct OneSample {
  OneSample(int horizon, StateArray s)
      : states(static_cast<std::size_t>(horizon + 1) * 6), controls(horizon * 2, 0.0f), costs(1, 0.0f) {
    for (int t = 0; t <= horizon; ++t) {
      for (int i = 0; i < 6; ++i) states[t * 6 + i] = static_cast<float>(s[i]);
    }
    data.states = states;
    data.controls = controls;
    data.costs = costs;
    data.num_samples = 1;
    data.horizon = horizon;
  }
  std::vector<float> states, controls, costs;
  CriticData data;
};

}  // namespace terrafe::control::test
