#pragma once
// Body-frame transitions: the training and adaptation samples of terrafe.
// See terrafe/core/body_frame.h for the model frame (DESIGN.md, "Conventions").

#include <string>
#include <vector>

#include "terrafe/core/types.h"

namespace terrafe::data {

struct Transition {
  double time = 0.0;      // measurement time of x_t, s
  StateArray state{};     // x_t: world pose (yaw unwrapped) + body velocities
  CommandArray command{}; // u_t, held over [t, t + dt)
  double dt = 0.0;        // true time to x_{t+1}, s
  StateArray delta{};     // model-frame increment dx (BodyFrameDelta(x_t, x_{t+1}))
};

// The transitions of one terrain from one run (a run with terrain switches gives
// one set per segment between triggers).
struct TransitionSet {
  std::string source;  // run folder or log name
  std::string scene;   // terrain label, e.g. "scene5"; empty when unknown
  double start_time = 0.0;
  double end_time = 0.0;
  std::vector<Transition> transitions;

  std::size_t size() const { return transitions.size(); }
  bool empty() const { return transitions.empty(); }
};

}  // namespace terrafe::data
