#pragma once
// The function encoder's prior α: the mean of per-terrain ridge fits (the paper's
// (G + λI) α = F with the model's λ), one fit per terrain. Computed by training when it
// writes the runtime model (so a robot gets it without the training logs), and by
// adapt::MeanTerrainCoefficients for logs at hand.

#include <cstddef>
#include <span>
#include <string>
#include <vector>

#include "terrafe/data/transition.h"
#include "terrafe/models/basis_set.h"
#include "terrafe/models/runtime_model.h"

namespace terrafe::models {

struct TerrainTransitions {
  std::string scene;
  std::span<const data::Transition> transitions;
};

// Terrains with fewer than min_transitions transitions are skipped (and not listed in
// the prior's scenes); max_per_terrain > 0 subsamples evenly. Throws
// std::invalid_argument when no terrain is left. Needs a function-encoder basis set.
ModelPrior MeanTerrainPrior(const BasisSet& bases, const std::vector<TerrainTransitions>& terrains,
                            std::size_t min_transitions = 20, std::size_t max_per_terrain = 1000);

}  // namespace terrafe::models
