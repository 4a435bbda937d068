#pragma once
// The model frame of DESIGN.md: a transition (x_t, u_t, dt) -> x_{t+1} expressed in
// the body frame at t, which makes learned dynamics invariant to the robot's pose.
//
// dx = [dx_b, dy_b, dpsi, dvx, dvy, dwz]:
//   (dx_b, dy_b)  displacement from t to t+1 in body-t coordinates,
//   dpsi          heading change (unwrapped),
//   (dvx, dvy)    (vx, vy)_{t+1} rotated into body-t coordinates, minus (vx, vy)_t,
//   dwz           wz_{t+1} - wz_t.
// Rolling out inverts it exactly:
//   pose_{t+1} = pose_t ⊕ (dx_b, dy_b, dpsi);  v_{t+1} = R(dpsi)^T (v_t + (dvx, dvy)).

#include "terrafe/core/se2.h"
#include "terrafe/core/types.h"

namespace terrafe {

// Model-frame increment between consecutive states (psi must be unwrapped so that
// psi_next - psi is the true heading change).
StateArray BodyFrameDelta(const StateArray& x_t, const StateArray& x_next);

// x_{t+1} from x_t and a model-frame increment; the inverse of BodyFrameDelta.
StateArray ApplyBodyFrameDelta(const StateArray& x_t, const StateArray& delta);

// The model's input state: [0, 0, 0, vx, vy, wz] (pose removed).
StateArray ModelFrameState(const StateArray& x_t);

// The pose increment (dx_b, dy_b, dpsi) in body-t coordinates that the body velocities of
// x_t and x_next imply over dt, by the trapezoid rule: dpsi = (wz_t + wz_next)·dt/2 and
// (dx_b, dy_b) = (v_t + R(dpsi)·v_next)·dt/2 (v_next rotated from body t+1 into body t).
// Where it disagrees with the logged pose increment, the logged twist and pose disagree
// (wheel slip on real odometry).
Pose2 TwistPoseIncrement(const StateArray& x_t, const StateArray& x_next, double dt);

// x_next with its pose replaced by x_t's pose composed with TwistPoseIncrement.
StateArray WithTwistIntegratedPose(const StateArray& x_t, const StateArray& x_next, double dt);

}  // namespace terrafe
