#include "terrafe/train/evaluate.h"

#include <algorithm>
#include <numeric>
#include <stdexcept>

#include "terrafe/core/rng.h"
#include "terrafe/core/shuffle.h"
#include "terrafe/models/function_encoder.h"

namespace terrafe::train {

ExampleQueryIndices DrawExamplesAndQueries(std::size_t n, const OneStepOptions& options) {
  const std::size_t num_examples = static_cast<std::size_t>(std::max(options.num_examples, 0));
  if (n < num_examples + 1) {
    throw std::invalid_argument("evaluation needs more than " + std::to_string(num_examples) +
                                " transitions, the set has " + std::to_string(n));
  }
  // The same seeded draw for every model: examples first, queries after.
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), 0);
  Rng rng(options.seed);
  if (options.consecutive_examples) {
    const auto start = static_cast<std::size_t>(rng.UniformInt(0, static_cast<std::int64_t>(n - num_examples)));
    std::rotate(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(start), order.end());
    Shuffle(order.begin() + static_cast<std::ptrdiff_t>(num_examples), order.end(), rng);
  } else {
    Shuffle(order.begin(), order.end(), rng);
  }
  std::size_t end = n;
  if (options.max_queries > 0) end = std::min(n, num_examples + static_cast<std::size_t>(options.max_queries));
  ExampleQueryIndices out;
  out.examples.assign(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(num_examples));
  out.queries.assign(order.begin() + static_cast<std::ptrdiff_t>(num_examples),
                     order.begin() + static_cast<std::ptrdiff_t>(end));
  return out;
}

OneStepResult EvaluateOneStep(const models::BasisSet& model, const std::vector<data::Transition>& transitions,
                              const OneStepOptions& options) {
  const bool is_fe = model.config().kind == models::ModelKind::kFunctionEncoder;
  const auto draw = DrawExamplesAndQueries(transitions.size(), options);
  std::vector<data::Transition> examples, queries;
  for (auto i : draw.examples) examples.push_back(transitions[i]);
  for (auto i : draw.queries) queries.push_back(transitions[i]);

  OneStepResult result;
  const models::ModelBatch query_batch = ToModelBatch(queries);
  const models::StateBatch query_targets = TargetBatch(queries);
  models::StateBatch predictions;
  if (is_fe) {
    models::FunctionEncoder fe(model);
    result.coefficients = fe.FitCoefficients(ToModelBatch(examples), TargetBatch(examples));
    predictions = fe.Predict(query_batch);
  } else {
    predictions = model.Increments(query_batch)[0];
  }
  const models::StateBatch error = predictions - query_targets;
  result.num_queries = static_cast<long>(queries.size());
  result.mse_per_component = error.array().square().colwise().mean().transpose();
  result.mse = error.array().square().mean();
  return result;
}

}  // namespace terrafe::train
