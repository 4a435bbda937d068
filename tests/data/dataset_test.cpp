#include "terrafe/data/dataset.h"

#include <gtest/gtest.h>

namespace terrafe::data {
namespace {

TransitionSet MakeSet(const std::string& source, const std::string& scene, std::size_t n, double start) {
  TransitionSet set;
  set.source = source;
  set.scene = scene;
  set.start_time = start;
  set.end_time = start + static_cast<double>(n);
  for (std::size_t i = 0; i < n; ++i) {
    Transition t;
    t.time = start + static_cast<double>(i);
    set.transitions.push_back(t);
  }
  return set;
}

TEST(DatasetTest, GroupsAndMergesByScene) {
  const std::vector<TransitionSet> sets = {MakeSet("phoenix", "scene1", 3, 10), MakeSet("phoenix", "scene0", 2, 20),
                                           MakeSet("phoenix", "scene1", 4, 30), MakeSet("sim", "scene1", 1, 0),
                                           MakeSet("grass", "", 5, 0)};
  EXPECT_EQ(SceneLabels(sets), (std::vector<std::string>{"", "scene0", "scene1"}));
  EXPECT_EQ(CountTransitions(sets), 15u);
  const auto groups = GroupByScene(sets);
  ASSERT_EQ(groups.size(), 3u);
  EXPECT_EQ(groups.at("scene1").size(), 3u);

  const auto merged = MergeByScene(sets);
  ASSERT_EQ(merged.size(), 3u);
  const TransitionSet& ice = merged[2];
  EXPECT_EQ(ice.scene, "scene1");
  EXPECT_EQ(ice.size(), 8u);
  EXPECT_EQ(ice.source, "phoenix;sim");
  EXPECT_EQ(ice.start_time, 0.0);
  EXPECT_EQ(ice.end_time, 34.0);
  EXPECT_EQ(ice.transitions[3].time, 30.0);  // input order

  const auto ice_transitions = TransitionsOfScene(sets, "scene1");
  EXPECT_EQ(ice_transitions.size(), 8u);
  EXPECT_TRUE(TransitionsOfScene(sets, "scene9").empty());
}

}  // namespace
}  // namespace terrafe::data
