#include "terrafe/data/split.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <numeric>

#include "terrafe/core/hash.h"
#include "terrafe/core/options.h"
#include "terrafe/core/rng.h"
#include "terrafe/core/shuffle.h"

namespace terrafe::data {
namespace {

TransitionSet Subset(const TransitionSet& set, const std::vector<std::size_t>& indices) {
  TransitionSet out;
  out.source = set.source;
  out.scene = set.scene;
  out.start_time = set.start_time;
  out.end_time = set.end_time;
  out.transitions.reserve(indices.size());
  for (std::size_t i : indices) out.transitions.push_back(set.transitions[i]);
  return out;
}

}  // namespace

bool SplitOptions::IsValid(std::string* error) const {
  OptionsChecker check("SplitOptions");
  check.Require(train_fraction >= 0.0 && train_fraction <= 1.0, "train_fraction", train_fraction,
                "must be in [0, 1]");
  return check.Finish(error);
}

std::uint64_t SplitStreamId(const TransitionSet& set) {
  std::uint64_t h = Fnv1a64(set.source);
  h = Fnv1a64(std::string_view("\0", 1), h);
  h = Fnv1a64(set.scene, h);
  const std::uint64_t start_bits = std::bit_cast<std::uint64_t>(set.start_time);
  h ^= start_bits + 0x9e3779b97f4a7c15ULL + (h << 6) + (h >> 2);
  return h;
}

std::size_t TrainCount(std::size_t n, double train_fraction, std::uint64_t seed) {
  const double exact = train_fraction * static_cast<double>(n);
  const auto nearest = static_cast<std::size_t>(std::llround(exact));
  if (n == 0 || (nearest > 0 && nearest < n)) return nearest;
  // Nearest rounding would leave one side empty (a set of 1-2 transitions at 80/20): round
  // at random instead, so that over many short sets each side gets its fraction.
  const double floor = std::floor(exact);
  const double u = static_cast<double>(Rng(seed ^ 0x5851f42d4c957f2dULL).engine()() >> 11) * 0x1.0p-53;
  return static_cast<std::size_t>(floor) + (u < exact - floor ? 1 : 0);
}

IndexSplit SplitIndices(std::size_t n, double train_fraction, std::uint64_t seed, bool contiguous) {
  const std::size_t n_train = TrainCount(n, train_fraction, seed);
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t{0});
  if (!contiguous) {
    // Fisher-Yates with our own index draws: std::shuffle's output differs between
    // standard libraries.
    Rng rng(seed);
    Shuffle(order.begin(), order.end(), rng);
  }
  IndexSplit split;
  split.train.assign(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(n_train));
  split.test.assign(order.begin() + static_cast<std::ptrdiff_t>(n_train), order.end());
  std::sort(split.train.begin(), split.train.end());
  std::sort(split.test.begin(), split.test.end());
  return split;
}

TrainTestSplit SplitTrainTest(const std::vector<TransitionSet>& sets, const SplitOptions& options) {
  Validate(options);
  TrainTestSplit out;
  const Rng root(options.seed);
  for (const TransitionSet& set : sets) {
    const std::uint64_t stream_seed = root.Fork(SplitStreamId(set)).engine()();
    const IndexSplit split = SplitIndices(set.size(), options.train_fraction, stream_seed, options.contiguous);
    out.train.push_back(Subset(set, split.train));
    out.test.push_back(Subset(set, split.test));
  }
  return out;
}

}  // namespace terrafe::data
