#include "terrafe/experiments/one_step_eval.h"

#include <gtest/gtest.h>

namespace terrafe::experiments {
namespace {

TEST(OneStepSummary, MedianMinMaxOverModelsSharingALabel) {
  OneStepTable table;
  table.models = {"FE", "NODE", "FE", "FE", "NODE"};
  table.scenes = {"scene5"};
  table.roles = {"interpolation"};
  table.num_queries = {100};
  table.mse = {{3.0, 10.0, 1.0, 2.0, 20.0}};
  const auto summary = SummarizeByLabel(table);
  ASSERT_EQ(summary.labels, (std::vector<std::string>{"FE", "NODE"}));
  EXPECT_EQ(summary.runs, (std::vector<int>{3, 2}));
  EXPECT_DOUBLE_EQ(summary.median[0][0], 2.0);
  EXPECT_DOUBLE_EQ(summary.min[0][0], 1.0);
  EXPECT_DOUBLE_EQ(summary.max[0][0], 3.0);
  EXPECT_DOUBLE_EQ(summary.median[0][1], 15.0);
  EXPECT_NE(FormatOneStepTable(table).find("2 [1, 3]"), std::string::npos) << FormatOneStepTable(table);
}

}  // namespace
}  // namespace terrafe::experiments
