#include "terrafe/data/dataset.h"

#include <algorithm>

namespace terrafe::data {

std::vector<std::string> SceneLabels(const std::vector<TransitionSet>& sets) {
  std::vector<std::string> labels;
  for (const TransitionSet& set : sets) labels.push_back(set.scene);
  std::sort(labels.begin(), labels.end());
  labels.erase(std::unique(labels.begin(), labels.end()), labels.end());
  return labels;
}

std::map<std::string, std::vector<TransitionSet>> GroupByScene(const std::vector<TransitionSet>& sets) {
  std::map<std::string, std::vector<TransitionSet>> groups;
  for (const TransitionSet& set : sets) groups[set.scene].push_back(set);
  return groups;
}

std::vector<TransitionSet> MergeByScene(const std::vector<TransitionSet>& sets) {
  std::vector<TransitionSet> merged;
  for (const auto& [scene, group] : GroupByScene(sets)) {
    TransitionSet out;
    out.scene = scene;
    std::vector<std::string> sources;
    bool first = true;
    for (const TransitionSet& set : group) {
      if (std::find(sources.begin(), sources.end(), set.source) == sources.end()) sources.push_back(set.source);
      out.start_time = first ? set.start_time : std::min(out.start_time, set.start_time);
      out.end_time = first ? set.end_time : std::max(out.end_time, set.end_time);
      first = false;
      out.transitions.insert(out.transitions.end(), set.transitions.begin(), set.transitions.end());
    }
    for (std::size_t i = 0; i < sources.size(); ++i) out.source.append(i ? ";" : "").append(sources[i]);
    merged.push_back(std::move(out));
  }
  return merged;
}

std::vector<Transition> TransitionsOfScene(const std::vector<TransitionSet>& sets, std::string_view scene) {
  std::vector<Transition> out;
  for (const TransitionSet& set : sets) {
    if (set.scene == scene) out.insert(out.end(), set.transitions.begin(), set.transitions.end());
  }
  return out;
}

std::size_t CountTransitions(const std::vector<TransitionSet>& sets) {
  std::size_t n = 0;
  for (const TransitionSet& set : sets) n += set.size();
  return n;
}

}  // namespace terrafe::data
