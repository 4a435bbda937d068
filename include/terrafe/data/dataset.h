#pragma once
// Grouping transition sets by terrain: training and evaluation want "all transitions of
// scene X across runs".

#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "terrafe/data/transition.h"

namespace terrafe::data {

// The distinct scene labels of `sets`, sorted ("" included if present).
std::vector<std::string> SceneLabels(const std::vector<TransitionSet>& sets);

// The sets grouped by scene label, each group in input order.
std::map<std::string, std::vector<TransitionSet>> GroupByScene(const std::vector<TransitionSet>& sets);

// One set per scene: the concatenation of that scene's sets in input order. source lists
// the distinct sources joined by ';'; start/end time are the min/max. The result is not
// an unbroken chain.
std::vector<TransitionSet> MergeByScene(const std::vector<TransitionSet>& sets);

// All transitions of `scene` across `sets`, in input order.
std::vector<Transition> TransitionsOfScene(const std::vector<TransitionSet>& sets, std::string_view scene);

// Total number of transitions.
std::size_t CountTransitions(const std::vector<TransitionSet>& sets);

}  // namespace terrafe::data
