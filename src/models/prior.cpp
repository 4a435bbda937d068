#include "terrafe/models/prior.h"

#include <algorithm>
#include <stdexcept>

#include "terrafe/models/function_encoder.h"
#include "terrafe/models/transition_batch.h"

namespace terrafe::models {

ModelPrior MeanTerrainPrior(const BasisSet& bases, const std::vector<TerrainTransitions>& terrains,
                            std::size_t min_transitions, std::size_t max_per_terrain) {
  if (bases.config().kind != ModelKind::kFunctionEncoder) {
    throw std::invalid_argument("MeanTerrainPrior: a prior over coefficients needs a function encoder");
  }
  Eigen::VectorXd sum = Eigen::VectorXd::Zero(bases.num_bases());
  ModelPrior prior;
  for (const auto& terrain : terrains) {
    const std::size_t n = terrain.transitions.size();
    if (n < std::max<std::size_t>(min_transitions, 1)) continue;
    std::vector<data::Transition> chosen;
    if (max_per_terrain > 0 && n > max_per_terrain) {
      for (std::size_t i = 0; i < max_per_terrain; ++i) chosen.push_back(terrain.transitions[i * n / max_per_terrain]);
    } else {
      chosen.assign(terrain.transitions.begin(), terrain.transitions.end());
    }
    const auto system = BuildCoefficientSystem(EvaluateBases(bases, ToModelBatch(chosen)), TargetBatch(chosen));
    sum += SolveRidge(system, bases.config().ridge_lambda);
    prior.scenes.push_back(terrain.scene);
  }
  if (prior.scenes.empty()) {
    throw std::invalid_argument("MeanTerrainPrior: no terrain has at least " + std::to_string(min_transitions) +
                                " transitions");
  }
  const Eigen::VectorXd mean = sum / static_cast<double>(prior.scenes.size());
  prior.alpha.assign(mean.data(), mean.data() + mean.size());
  return prior;
}

}  // namespace terrafe::models
