#pragma once
// One-step evaluation of a trained model on a set of transitions, the paper's metric:
// mean squared error of the predicted model-frame increment over the 6 components, in
// raw units. A function encoder first identifies its coefficients from
// `num_examples` transitions drawn (seeded) from the set; every model is then scored
// on the same remaining transitions, so FE and NODE numbers are comparable.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/batch.h"
#include "terrafe/models/transition_batch.h"

namespace terrafe::train {

struct OneStepResult {
  double mse = 0.0;
  long num_queries = 0;
  Eigen::VectorXd coefficients;  // FE only
  Eigen::VectorXd mse_per_component;  // [6]
};

struct OneStepOptions {
  int num_examples = 100;
  int max_queries = 0;  // 0: all remaining transitions
  std::uint64_t seed = 0;
  // true: the examples are num_examples consecutive transitions at a seeded random
  // start (a few seconds of driving, as online); false: a seeded random subset.
  bool consecutive_examples = false;
};

// Which of n transitions are examples and which are queries (indices), as EvaluateOneStep draws them.
struct ExampleQueryIndices {
  std::vector<std::size_t> examples;
  std::vector<std::size_t> queries;
  bool operator==(const ExampleQueryIndices&) const = default;
};
ExampleQueryIndices DrawExamplesAndQueries(std::size_t n, const OneStepOptions& options);

OneStepResult EvaluateOneStep(const models::BasisSet& model, const std::vector<data::Transition>& transitions,
                              const OneStepOptions& options);

// Model inputs and targets (true increments) of a list of transitions.
using models::TargetBatch;
using models::ToModelBatch;

}  // namespace terrafe::train
