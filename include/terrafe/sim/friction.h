#pragma once
// Tire friction curves in the style of Unity's WheelFrictionCurve.
//
// A curve maps a dimensionless slip (see vehicle.h for how the simulator defines the
// longitudinal and lateral slips) to a friction coefficient; the tire force is
// Evaluate(slip) × the wheel's normal load, opposing the slip.
//
//   value
//     ^      extremum
//   ve|        .--.
//     |      /      \ smooth fall         asymptote
//   va|     /         `-.______________________ (flat beyond)
//     |    /
//     |   /  smooth rise
//     +--+-----+------+------------------------> |slip|
//     0       se      sa
//
// For s = |slip|:
//   0 <= s < se:   ve · (1 − (1 − s/se)³)          rises from (0,0) with slope 3·ve/se,
//                                                   reaches (se, ve) with zero slope;
//   se <= s < sa:  ve + (va − ve) · smoothstep(u),  u = (s − se)/(sa − se), zero slope at
//                                                   both knots (smoothstep = 3u² − 2u³);
//   s >= sa:       va                               flat.
// Both values are multiplied by `stiffness`; the curve is odd: f(−s) = −f(s).
// The rise is the steepest monotone cubic with zero end slope, so small slips give the
// near-linear "cornering/traction stiffness" of a real tire (slope 3·ve/se at 0).

#include <string>

namespace terrafe::sim {

struct FrictionCurve {
  double extremum_slip = 0.4;    // se > 0
  double extremum_value = 1.0;   // ve >= 0 (before stiffness)
  double asymptote_slip = 0.8;   // sa > se
  double asymptote_value = 0.5;  // va >= 0 (before stiffness)
  double stiffness = 1.0;        // >= 0, scales both values

  // Friction coefficient at `slip` (odd in slip).
  double Evaluate(double slip) const;
  // Evaluate(slip) and its derivative d/dslip (even in slip) in one call.
  double Evaluate(double slip, double* slope) const;

  bool IsValid(std::string* error) const;
  // Same check with the field names prefixed by `name` (e.g. "ice.forward").
  bool IsValid(const std::string& name, std::string* error) const;

  bool operator==(const FrictionCurve&) const = default;
};

// Parameter-wise convex combination (1 − theta)·a + theta·b, theta in [0, 1].
FrictionCurve Blend(const FrictionCurve& a, const FrictionCurve& b, double theta);

}  // namespace terrafe::sim
