#pragma once
// Seeded random numbers. Every random thing in terrafe takes an Rng (or a seed),
// so every run can be replayed. Streams for sub-components are derived with
// Fork(), which depends only on the parent seed and the stream id.
//
// Portable: the same seed gives the same numbers with any standard library. The
// engine is std::mt19937_64 (its output sequence is fixed by the C++ standard); the
// <random> distributions are not (their algorithms are implementation-defined), so
// every conversion below is terrafe's own fixed recipe (src/core/rng.cpp, compiled
// without floating-point contraction, with no libm call other than sqrt):
//   Uniform      the top 53 bits of one engine output times 2^-53, in [0, 1), scaled;
//   Normal       Marsaglia's polar method on two such uniforms mapped to [-1, 1),
//                with a fixed series for the logarithm; the second value of each
//                accepted pair is returned by the next call;
//   UniformInt   one engine output modulo the range, rejecting the biased low outputs.

#include <cstdint>
#include <random>

namespace terrafe {

class Rng {
 public:
  explicit Rng(std::uint64_t seed) : seed_(seed), engine_(Mix(seed)) {}

  std::uint64_t seed() const { return seed_; }

  // Uniform in [lo, hi).
  double Uniform(double lo = 0.0, double hi = 1.0);
  double Normal(double mean = 0.0, double stddev = 1.0);
  // Uniform integer in [lo, hi] (lo <= hi).
  std::int64_t UniformInt(std::int64_t lo, std::int64_t hi);
  bool Bernoulli(double p) { return Uniform() < p; }

  // An independent generator for a named sub-stream.
  Rng Fork(std::uint64_t stream) const { return Rng(Mix(seed_ ^ Mix(stream + 0x9e3779b97f4a7c15ULL))); }

  std::mt19937_64& engine() { return engine_; }

 private:
  // SplitMix64 finaliser: decorrelates nearby seeds.
  static std::uint64_t Mix(std::uint64_t z) {
    z += 0x9e3779b97f4a7c15ULL;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }

  std::uint64_t seed_;
  std::mt19937_64 engine_;
  bool has_spare_normal_ = false;  // the polar method's second value, not yet returned
  double spare_normal_ = 0.0;
};

}  // namespace terrafe
