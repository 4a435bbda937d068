#include "terrafe/core/options.h"

#include <gtest/gtest.h>

namespace terrafe {
namespace {

struct ExampleOptions {
  int num_threads = 2;
  double mass = 280.0;
  bool IsValid(std::string* error) const {
    OptionsChecker check("ExampleOptions");
    check.Require(num_threads > 0, "num_threads", num_threads, "must be > 0");
    check.Require(mass > 0, "mass", mass, "must be > 0");
    return check.Finish(error);
  }
};

TEST(OptionsChecker, NamesEveryFailingFieldWithValueAndRule) {
  ExampleOptions options;
  std::string error;
  EXPECT_TRUE(options.IsValid(&error));
  EXPECT_TRUE(error.empty());
  options.num_threads = 0;
  options.mass = -1;
  EXPECT_FALSE(options.IsValid(&error));
  EXPECT_EQ(error, "ExampleOptions.num_threads = 0: must be > 0; ExampleOptions.mass = -1: must be > 0");
  EXPECT_THROW(Validate(options), OptionsError);
}

TEST(InputError, MessageNamesFileLineAndField) {
  const InputError error("odom.csv", 12, "xVel", "not a number: 'abc'");
  EXPECT_STREQ(error.what(), "odom.csv:12: field 'xVel': not a number: 'abc'");
  EXPECT_EQ(error.line(), 12u);
}

}  // namespace
}  // namespace terrafe
