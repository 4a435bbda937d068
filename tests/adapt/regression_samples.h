#pragma once
// Synthetic regression samples for the adapt tests: a random basis matrix G (6 × k) and
// the target G α plus Gaussian noise.

#include <Eigen/Core>

#include "terrafe/adapt/least_squares.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/types.h"

namespace terrafe::adapt::testing {

inline RegressionSample RandomSample(Rng& rng, const Eigen::VectorXd& alpha, double noise) {
  RegressionSample s;
  s.basis.resize(kStateDim, static_cast<Eigen::Index>(alpha.size()));
  for (Eigen::Index r = 0; r < s.basis.rows(); ++r) {
    for (Eigen::Index c = 0; c < s.basis.cols(); ++c) s.basis(r, c) = rng.Normal(0.0, 0.3);
  }
  s.target = s.basis * alpha;
  for (int c = 0; c < kStateDim; ++c) s.target[c] += rng.Normal(0.0, noise);
  return s;
}

}  // namespace terrafe::adapt::testing
