// The rollout engine's workspace estimate and its refusal of a K it cannot hold
// (issue 12 C.17), instead of std::bad_alloc.
#include <string>

#include <gtest/gtest.h>

#include "rollout_engine_test_util.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/core/memory.h"

namespace terrafe::control {
namespace {

models::ModelConfig SmallConfig() {
  models::ModelConfig config;
  config.num_bases = 2;
  config.hidden = {16};
  return config;
}

TEST(EngineMemory, WorkspaceBytesAreExactForASmallConfig) {
  RolloutEngineOptions o;
  o.precision = Precision::kFp32;
  o.num_threads = 1;
  o.max_samples = 10;
  // One worker of 10 rows, each buffer rounded up to 64 bytes: in0 and in 10·8·4 = 320
  // each, tmp and split unused (64 each), two activations 10·16·4 = 640 each, kout,
  // ksum and acc 10·6·4 = 240 -> 256 each, and 10 "bad" flags.
  EXPECT_EQ(NeuralRolloutEngine::WorkspaceBytes(SmallConfig(), o), 320u + 320 + 64 + 64 + 1280 + 768 + 10);
  // Two workers of 5 rows: in0, in 160 -> 192; activations 320; kout... 120 -> 128; 5 flags.
  o.num_threads = 2;
  EXPECT_EQ(NeuralRolloutEngine::WorkspaceBytes(SmallConfig(), o), 2u * (192 + 192 + 64 + 64 + 640 + 384 + 5));
  // And the engine builds with it.
  const auto bases = test::RandomBasisSet(SmallConfig(), 1);
  EXPECT_NO_THROW(NeuralRolloutEngine(bases, o));
}

TEST(EngineMemory, AHugeSampleCountIsRefusedWithTheNumbersBeforeAllocating) {
  models::ModelConfig config;  // the paper's [8, 128, 128, 6] × 8
  RolloutEngineOptions o;
  o.num_threads = 1;
  o.max_samples = 2'000'000'000;
  const auto needed = NeuralRolloutEngine::WorkspaceBytes(config, o);
  EXPECT_GT(needed, 2'000'000'000ull * 1024);  // two 128-wide fp32 activations per row alone
  const auto bases = test::RandomBasisSet(config, 2);
  try {
    NeuralRolloutEngine engine(bases, o);
    FAIL() << "allocated " << FormatBytes(needed);
  } catch (const InsufficientMemoryError& e) {
    EXPECT_NE(std::string(e.what()).find("the rollout engine's workspace needs " + FormatBytes(needed) +
                                         " for K = 2000000000 samples over 1 worker(s), this machine has "),
              std::string::npos)
        << e.what();
  }
}

}  // namespace
}  // namespace terrafe::control
