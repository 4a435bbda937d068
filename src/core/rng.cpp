#include "terrafe/core/rng.h"

#include <cmath>

namespace terrafe {
namespace {

// [0, 1) from the top 53 bits: every value is a multiple of 2^-53, exactly representable.
double UnitUniform(std::mt19937_64& engine) { return static_cast<double>(engine() >> 11) * 0x1.0p-53; }

// ln(s) for s > 0 (finite), with only IEEE-exact operations, so that it does not
// depend on the C library's log: s = m·2^e with m in [√½, √2), then
// ln m = 2·atanh(f) = 2(f + f³/3 + f⁵/5 + …), f = (m − 1)/(m + 1), |f| <= 0.1716
// (11 terms: the next is below 2^-60 relative), and e·ln 2 in two parts.
double PortableLog(double s) {
  int e = 0;
  double m = std::frexp(s, &e);  // s = m·2^e, m in [0.5, 1)
  if (m < 0.70710678118654752440) {
    m *= 2.0;
    --e;
  }
  const double f = (m - 1.0) / (m + 1.0);
  const double f2 = f * f;
  double series = 1.0 / 21.0;
  for (int k = 9; k >= 0; --k) series = 1.0 / (2 * k + 1) + f2 * series;
  constexpr double kLn2Hi = 6.93147180369123816490e-01;  // ln 2, low 21 bits zero: e·kLn2Hi is exact
  constexpr double kLn2Lo = 1.90821492927058770002e-10;  // ln 2 − kLn2Hi
  const double exponent = static_cast<double>(e);
  return exponent * kLn2Hi + (exponent * kLn2Lo + 2.0 * f * series);
}

}  // namespace

double Rng::Uniform(double lo, double hi) { return lo + (hi - lo) * UnitUniform(engine_); }

double Rng::Normal(double mean, double stddev) {
  double z = 0.0;
  if (has_spare_normal_) {
    has_spare_normal_ = false;
    z = spare_normal_;
  } else {
    double u = 0.0, v = 0.0, s = 0.0;
    do {
      u = 2.0 * UnitUniform(engine_) - 1.0;
      v = 2.0 * UnitUniform(engine_) - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double scale = std::sqrt(-2.0 * PortableLog(s) / s);  // sqrt is correctly rounded (IEEE 754)
    spare_normal_ = v * scale;
    has_spare_normal_ = true;
    z = u * scale;
  }
  return mean + stddev * z;
}

std::int64_t Rng::UniformInt(std::int64_t lo, std::int64_t hi) {
  // range = hi − lo + 1 in unsigned arithmetic; 0 means the full 2^64.
  const std::uint64_t range = static_cast<std::uint64_t>(hi) - static_cast<std::uint64_t>(lo) + 1u;
  std::uint64_t x = engine_();
  if (range != 0) {
    // Outputs below 2^64 mod range would make the low residues likelier: draw again.
    const std::uint64_t biased_below = (0 - range) % range;
    while (x < biased_below) x = engine_();
    x %= range;
  }
  return static_cast<std::int64_t>(static_cast<std::uint64_t>(lo) + x);
}

}  // namespace terrafe
