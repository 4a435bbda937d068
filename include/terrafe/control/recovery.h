#pragma once
// Contact recovery: a behaviour that takes over from MPPI when the robot is touching a
// tree (the bumper signal) or has made no progress for a while, and backs it off.
//
// A real robot (and terrafe's simulator) stops dead against an obstacle; a planner whose
// model knows nothing of contacts keeps pushing into it. The recovery:
//   trigger  in contact (obstacle_side != 0), or the robot moved less than stuck_distance_m
//            over the last stuck_time_s (a full window of finite observations; a
//            non-finite state, or RestartStuckWindow(), starts the window afresh);
//   action   drive away from the obstacle for backoff_time_s at backoff_speed_mps —
//            backwards when the obstacle is ahead or when stuck without contact, forwards
//            when it is behind — with zero yaw rate, the speed ramped at rate_limit_mps2
//            from the last command; then hand back (finished() is true for that one step,
//            so that the caller can reset the planner's warm start).
// Allocation-free after construction.

#include <string>
#include <string_view>
#include <vector>

#include "terrafe/core/types.h"

namespace terrafe::control {

struct RecoveryOptions {
  bool enabled = true;
  double backoff_speed_mps = 0.6;  // > 0, magnitude
  double backoff_time_s = 1.2;     // > 0
  double stuck_time_s = 5.0;       // > 0: window for "no progress"
  double stuck_distance_m = 0.3;   // >= 0: less displacement than this over the window = stuck (0: off)
  double rate_limit_mps2 = 2.5;    // > 0: speed ramp of the back-off
  bool IsValid(std::string* error) const;
};

class ContactRecovery {
 public:
  // dt_s: the control period (> 0). Throws OptionsError.
  ContactRecovery(const RecoveryOptions& options, double dt_s);

  // Forgets the history (new trial).
  void Reset();
  // Starts the "no progress" window afresh. The controller calls it while it cannot plan
  // (a safe stop): a robot that is stopped on purpose is not stuck, and the back-off
  // drives blind.
  void RestartStuckWindow() { history_count_ = history_head_ = 0; }
  // One control step. state: the measured state; obstacle_side: +1 when in contact with an
  // obstacle ahead of the robot's centre (body x > 0), −1 behind, 0 when not in contact;
  // last_command: the command applied during the previous period. Returns true when the
  // recovery drives this step and writes *command (finite, |v| <= backoff speed, w = 0).
  bool Update(const StateArray& state, int obstacle_side, const CommandArray& last_command, CommandArray* command);

  bool active() const { return remaining_steps_ > 0; }
  // True on the step at which a back-off has just ended (the planner takes over again).
  bool finished() const { return finished_; }
  int num_triggers() const { return num_triggers_; }
  std::string_view last_reason() const { return reason_; }  // "contact" | "stuck" | "none"
  const RecoveryOptions& options() const { return options_; }

 private:
  RecoveryOptions options_;
  double dt_;
  int backoff_steps_ = 1;
  int window_ = 1;                   // steps in the stuck window
  std::vector<double> history_;      // ring of [x, y]
  int history_count_ = 0, history_head_ = 0;
  int remaining_steps_ = 0;
  double direction_ = -1.0;          // sign of the back-off speed
  bool finished_ = false;
  int num_triggers_ = 0;
  std::string_view reason_ = "none";
};

}  // namespace terrafe::control
