// The progress line: exact text, and a resumed run's rate counting only its own units.
#include "terrafe/core/progress.h"

#include <string>

#include <gtest/gtest.h>

namespace terrafe {
namespace {

TEST(Progress, AFreshRunsEtaIsTheRemainingUnitsOverItsRate) {
  // 250 of 1000 in 50 s: 5 units/s, 750 left = 150 s.
  EXPECT_EQ(FormatProgress("train fe", 250, 1000, 0, 50.0),
            "train fe [#######.....................]  25% 250/1000  50.0s elapsed, ETA 2m30s");
  EXPECT_EQ(FormatProgress("collect", 0, 10, 0, 0.0),
            "collect [............................]   0% 0/10  0.0s elapsed, ETA ?");
  EXPECT_EQ(FormatProgress("collect", 10, 10, 0, 3.0),
            "collect [############################] 100% 10/10  3.0s elapsed, ETA 0s");
}

// A training resumed at step 5000 that has done 10 steps in 10 s runs at 1 step/s: 4990
// steps left are 1h23m, not the 10 s that 5010 steps / 10 s would give.
TEST(Progress, AResumedRunsRateCountsOnlyTheUnitsItDidItself) {
  EXPECT_EQ(FormatProgress("train fe", 5010, 10000, 5000, 10.0),
            "train fe [##############..............]  50% 5010/10000  10.0s elapsed, ETA 1h23m (resumed at 5000)");
  // Just resumed: nothing done yet in this run, so no rate and no ETA.
  EXPECT_EQ(FormatProgress("train fe", 5000, 10000, 5000, 0.5),
            "train fe [##############..............]  50% 5000/10000  0.5s elapsed, ETA ? (resumed at 5000)");
}

TEST(Progress, OutOfRangeCountsAreClampedToTheTotal) {
  EXPECT_EQ(FormatProgress("x", 12, 10, 0, 2.0), "x [############################] 100% 10/10  2.0s elapsed, ETA 0s");
  EXPECT_EQ(FormatProgress("x", -3, 10, 0, 2.0), "x [............................]   0% 0/10  2.0s elapsed, ETA ?");
  EXPECT_EQ(FormatProgress("x", 0, 0, 0, 1.0), "x [............................]   0% 0/1  1.0s elapsed, ETA ?");
}

}  // namespace
}  // namespace terrafe
