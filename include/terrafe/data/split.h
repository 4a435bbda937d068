#pragma once
// Seeded train/test split within each TransitionSet (the paper's 80/20 split within each
// scene). Each set is split with its own random stream, derived from the seed and the
// set's identity (source, scene, start time), so a set's split depends only on the seed
// and that set: same seed -> same split, and adding or removing other sets or scenes
// does not change it.

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "terrafe/data/transition.h"

namespace terrafe::data {

struct SplitOptions {
  // In [0, 1]; round(train_fraction * n) transitions of a set train, except where that
  // leaves one side empty (sets of 1-2 transitions at 0.8): there the count is rounded up
  // with probability frac(train_fraction * n) (seeded), so short segments split 80/20 in
  // expectation instead of all going to train.
  double train_fraction = 0.8;
  std::uint64_t seed = 0;
  // false: a random subset (transitions keep their time order, chains are broken);
  // true: the first part of each set trains, the tail tests (chains kept, for k-step tests).
  bool contiguous = false;

  bool IsValid(std::string* error) const;
};

struct TrainTestSplit {
  std::vector<TransitionSet> train;  // one per input set (possibly empty), same metadata
  std::vector<TransitionSet> test;
};

// Throws OptionsError for invalid options.
TrainTestSplit SplitTrainTest(const std::vector<TransitionSet>& sets, const SplitOptions& options = {});

// The number of train transitions of a set of n (see SplitOptions::train_fraction).
std::size_t TrainCount(std::size_t n, double train_fraction, std::uint64_t seed);

// The split of one set of n transitions: sorted indices of the train and test parts.
struct IndexSplit {
  std::vector<std::size_t> train;
  std::vector<std::size_t> test;
};
IndexSplit SplitIndices(std::size_t n, double train_fraction, std::uint64_t seed, bool contiguous = false);

// The stream id SplitTrainTest uses for a set (a hash of source, scene and start time).
std::uint64_t SplitStreamId(const TransitionSet& set);

}  // namespace terrafe::data
