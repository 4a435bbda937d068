// --precision on the command line: typos are usage errors (exit 2) that name the accepted
// values, before any work; int8 is accepted where a precision is; `bench accuracy` runs.
#include <gtest/gtest.h>

#include <string>
#include <utility>
#include <vector>

#include "terrafe/experiments/subprocess.h"

namespace terrafe {
namespace {

experiments::ProcessResult Terrafe(std::vector<std::string> args) {
  args.insert(args.begin(), TERRAFE_CLI_PATH);
  return experiments::RunProcess(args);
}

bool CpuHasVnni() { return __builtin_cpu_supports("avx512vnni") && __builtin_cpu_supports("avx512bw"); }

TEST(CliPrecision, TyposAreUsageErrorsNamingTheAcceptedValues) {
  // Each launch costs ~1 s (the binary links LibTorch): one bad value per command.
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"mppi", "int4"}, {"mppi", "fp32,int9"}, {"rollout", "fp32,"}, {"controller", "ALL"}, {"accuracy", "fp16"}};
  for (const auto& [cmd, value] : cases) {
    const auto run = Terrafe({"bench", cmd, "--precision", value});
    EXPECT_EQ(run.exit_code, 2) << cmd << " " << value << ": " << run.output;
    EXPECT_NE(run.output.find("accepted: fp32, bf16, int8"), std::string::npos) << cmd << ": " << run.output;
    EXPECT_EQ(run.output.find("K=1000"), std::string::npos) << "work started before the check: " << run.output;
  }
  const auto nav = Terrafe({"navigate", "--precision", "int4"});
  EXPECT_EQ(nav.exit_code, 2) << nav.output;
  EXPECT_NE(nav.output.find("int8"), std::string::npos) << nav.output;
  const auto help = Terrafe({"navigate", "--help"});
  EXPECT_NE(help.output.find("{fp32,bf16,int8}"), std::string::npos) << help.output;
}

// A small `bench accuracy` (random paper-size weights): every requested precision gets a
// row, fp32 first with zero error, and int8 runs on VNNI kernels.
TEST(CliPrecision, BenchAccuracyReportsEachPrecision) {
  if (!CpuHasVnni()) GTEST_SKIP() << "no AVX-512 VNNI on this CPU";
  const auto run = Terrafe({"bench", "accuracy", "-q", "--samples", "16", "--horizon", "50", "--threads", "1",
                            "--precision", "fp32,int8"});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("| fp32 | 0.0000 |"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("| int8 |"), std::string::npos) << run.output;
  EXPECT_EQ(run.output.find("| bf16 |"), std::string::npos) << run.output;
  EXPECT_NE(run.output.find("pos. error @5 s"), std::string::npos) << run.output;
  EXPECT_EQ(run.output.find("@10 s"), std::string::npos) << "T = 50 ends at 5 s: " << run.output;
  EXPECT_NE(run.output.find("brg:avx512_core_vnni"), std::string::npos) << run.output;
}

}  // namespace
}  // namespace terrafe
