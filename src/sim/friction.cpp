#include "terrafe/sim/friction.h"

#include <cmath>

#include "terrafe/core/options.h"

namespace terrafe::sim {

double FrictionCurve::Evaluate(double slip, double* slope) const {
  const double s = std::abs(slip);
  double value = 0.0;
  double derivative = 0.0;
  if (s < extremum_slip) {
    const double one_minus_t = 1.0 - s / extremum_slip;
    value = extremum_value * (1.0 - one_minus_t * one_minus_t * one_minus_t);
    derivative = 3.0 * extremum_value * one_minus_t * one_minus_t / extremum_slip;
  } else if (s < asymptote_slip) {
    const double width = asymptote_slip - extremum_slip;
    const double u = (s - extremum_slip) / width;
    const double drop = asymptote_value - extremum_value;
    value = extremum_value + drop * u * u * (3.0 - 2.0 * u);
    derivative = drop * 6.0 * u * (1.0 - u) / width;
  } else {
    value = asymptote_value;
  }
  if (slope != nullptr) *slope = stiffness * derivative;
  return std::copysign(stiffness * value, slip);
}

double FrictionCurve::Evaluate(double slip) const { return Evaluate(slip, nullptr); }

bool FrictionCurve::IsValid(const std::string& name, std::string* error) const {
  OptionsChecker check(name);
  check.Require(std::isfinite(extremum_slip) && extremum_slip > 0, "extremum_slip", extremum_slip,
                "must be finite and > 0");
  check.Require(std::isfinite(asymptote_slip) && asymptote_slip > extremum_slip, "asymptote_slip",
                asymptote_slip, "must be finite and > extremum_slip");
  check.Require(std::isfinite(extremum_value) && extremum_value >= 0, "extremum_value", extremum_value,
                "must be finite and >= 0");
  check.Require(std::isfinite(asymptote_value) && asymptote_value >= 0, "asymptote_value",
                asymptote_value, "must be finite and >= 0");
  check.Require(std::isfinite(stiffness) && stiffness >= 0, "stiffness", stiffness,
                "must be finite and >= 0");
  return check.Finish(error);
}

bool FrictionCurve::IsValid(std::string* error) const { return IsValid("FrictionCurve", error); }

FrictionCurve Blend(const FrictionCurve& a, const FrictionCurve& b, double theta) {
  const auto mix = [theta](double x, double y) { return (1.0 - theta) * x + theta * y; };
  return {mix(a.extremum_slip, b.extremum_slip), mix(a.extremum_value, b.extremum_value),
          mix(a.asymptote_slip, b.asymptote_slip), mix(a.asymptote_value, b.asymptote_value),
          mix(a.stiffness, b.stiffness)};
}

}  // namespace terrafe::sim
