#include "terrafe/data/split.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <set>

#include "terrafe/core/error.h"

namespace terrafe::data {
namespace {

TransitionSet MakeSet(const std::string& source, const std::string& scene, std::size_t n, double start = 0.0) {
  TransitionSet set;
  set.source = source;
  set.scene = scene;
  set.start_time = start;
  for (std::size_t i = 0; i < n; ++i) {
    Transition t;
    t.time = start + 0.1 * static_cast<double>(i);
    t.dt = 0.1;
    set.transitions.push_back(t);
  }
  set.end_time = start + 0.1 * static_cast<double>(n);
  return set;
}

std::vector<double> Times(const TransitionSet& set) {
  std::vector<double> out;
  for (const Transition& t : set.transitions) out.push_back(t.time);
  return out;
}

TEST(SplitTest, DeterministicDisjointCoveringWithTheRightFraction) {
  const std::vector<TransitionSet> sets = {MakeSet("a", "scene0", 1000), MakeSet("a", "scene1", 37, 200.0),
                                           MakeSet("b", "scene0", 1)};
  SplitOptions options;
  options.seed = 42;
  const TrainTestSplit split = SplitTrainTest(sets, options);
  const TrainTestSplit again = SplitTrainTest(sets, options);
  ASSERT_EQ(split.train.size(), 3u);
  ASSERT_EQ(split.test.size(), 3u);
  for (std::size_t k = 0; k < sets.size(); ++k) {
    EXPECT_EQ(Times(split.train[k]), Times(again.train[k]));
    EXPECT_EQ(Times(split.test[k]), Times(again.test[k]));
    EXPECT_EQ(split.train[k].scene, sets[k].scene);
    EXPECT_EQ(split.test[k].source, sets[k].source);
    std::set<double> all;
    for (double t : Times(split.train[k])) EXPECT_TRUE(all.insert(t).second);
    for (double t : Times(split.test[k])) EXPECT_TRUE(all.insert(t).second) << "train and test overlap";
    EXPECT_EQ(all.size(), sets[k].size());
    if (sets[k].size() >= 3) {  // nearest rounding; 1-2 transitions round at random (below)
      EXPECT_EQ(split.train[k].size(), static_cast<std::size_t>(std::llround(0.8 * sets[k].size())));
    }
    // Kept in time order.
    EXPECT_TRUE(std::is_sorted(split.train[k].transitions.begin(), split.train[k].transitions.end(),
                               [](const Transition& a, const Transition& b) { return a.time < b.time; }));
  }
  EXPECT_EQ(split.train[0].size(), 800u);
  EXPECT_EQ(split.test[0].size(), 200u);
  EXPECT_EQ(split.train[1].size(), 30u);

  // A random subset, not a block; and another seed gives another subset.
  const auto times = Times(split.test[0]);
  EXPECT_GT(times.back() - times.front(), 50.0);
  options.seed = 43;
  EXPECT_NE(Times(SplitTrainTest(sets, options).test[0]), times);
}

TEST(SplitTest, SetsSplitIndependently) {
  const TransitionSet a = MakeSet("run", "scene0", 500);
  const TransitionSet b = MakeSet("run", "scene1", 500);
  SplitOptions options;
  options.seed = 7;
  const TrainTestSplit alone = SplitTrainTest({a}, options);
  const TrainTestSplit with_other = SplitTrainTest({b, a}, options);
  EXPECT_EQ(Times(alone.test[0]), Times(with_other.test[1]));
  // Same size, different identity: a different subset.
  EXPECT_NE(Times(with_other.test[0]), Times(with_other.test[1]));
}

TEST(SplitTest, FractionAndContiguousMode) {
  const TransitionSet set = MakeSet("run", "scene0", 100);
  SplitOptions options;
  options.train_fraction = 0.25;
  EXPECT_EQ(SplitTrainTest({set}, options).train[0].size(), 25u);
  options.contiguous = true;
  const TrainTestSplit split = SplitTrainTest({set}, options);
  EXPECT_EQ(split.train[0].transitions.back().time, set.transitions[24].time);
  EXPECT_EQ(split.test[0].transitions.front().time, set.transitions[25].time);
  options.train_fraction = 1.5;
  EXPECT_THROW(SplitTrainTest({set}, options), OptionsError);
  const IndexSplit empty = SplitIndices(0, 0.8, 1);
  EXPECT_TRUE(empty.train.empty() && empty.test.empty());
}

// Issue 12 A.1: a run split into many 1-2 transition segments sent every one of them to
// train (round(0.8) = 1, round(1.6) = 2) and left the test split empty.
TEST(SplitTest, ShortSegmentsSplitEightyTwentyInExpectation) {
  for (std::size_t n : {1u, 2u}) {
    std::vector<TransitionSet> sets;
    for (int i = 0; i < 2000; ++i) sets.push_back(MakeSet("run", "grass", n, 10.0 * i));
    SplitOptions options;
    options.seed = 3;
    const TrainTestSplit split = SplitTrainTest(sets, options);
    std::size_t train = 0, test = 0;
    for (std::size_t k = 0; k < sets.size(); ++k) {
      train += split.train[k].size();
      test += split.test[k].size();
      EXPECT_EQ(split.train[k].size() + split.test[k].size(), n);
    }
    const double fraction = static_cast<double>(test) / static_cast<double>(train + test);
    EXPECT_NEAR(fraction, 0.2, 0.03) << n << "-transition sets: " << train << " train, " << test << " test";
    // Still a property of the seed and the set alone.
    EXPECT_EQ(Times(SplitTrainTest({sets[17]}, options).test[0]), Times(split.test[17]));
  }
  // Where nearest rounding leaves both sides non-empty it is unchanged.
  for (std::size_t n = 3; n < 50; ++n) {
    EXPECT_EQ(TrainCount(n, 0.8, 99), static_cast<std::size_t>(std::llround(0.8 * n)));
  }
  EXPECT_EQ(TrainCount(1, 1.0, 5), 1u);
  EXPECT_EQ(TrainCount(1, 0.0, 5), 0u);
  EXPECT_EQ(TrainCount(0, 0.8, 5), 0u);
}

}  // namespace
}  // namespace terrafe::data
