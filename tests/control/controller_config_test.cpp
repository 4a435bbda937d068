// The controller's YAML config: the shipped example equals the defaults, unknown keys and
// bad values name file, line and key, critics merge by name, ToYaml reads back.
#include "terrafe/control/controller_config.h"

#include <filesystem>
#include <fstream>
#include <string>

#include <unistd.h>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"

namespace terrafe::control {
namespace {

std::string ErrorOf(const std::string& yaml) {
  try {
    (void)ParseControllerConfig(yaml, "test.yaml");
  } catch (const OptionsError& e) {
    return e.what();
  }
  return "";
}

TEST(ControllerConfig, TheShippedExampleHoldsTheDefaults) {
  const ControllerConfig c = LoadControllerConfig(std::string(TERRAFE_SOURCE_DIR) + "/configs/controller.yaml");
  EXPECT_EQ(ToJson(c), ToJson(ControllerConfig{}));
  EXPECT_EQ(c.mppi.num_samples, 256);
  EXPECT_EQ(c.mppi.horizon, 60);
  EXPECT_EQ(c.mppi.temperature, 1.0);
}

TEST(ControllerConfig, ReadsNav2StyleKeys) {
  const ControllerConfig c = ParseControllerConfig(R"(
controller:
  batch_size: 1000
  time_steps: 100
  model_dt_s: 0.05
  temperature: 0.5
  vx_std_mps: 0.3
rollout:
  precision: bf16
adaptation:
  method: window
  max_gap_periods: 3
  change_detection: {enabled: true, threshold: 9}
recovery:
  enabled: false
)",
                                                   "<string>");
  EXPECT_EQ(c.mppi.num_samples, 1000);
  EXPECT_EQ(c.mppi.horizon, 100);
  EXPECT_EQ(c.mppi.dt_s, 0.05);
  EXPECT_EQ(c.mppi.temperature, 0.5);
  EXPECT_EQ(c.mppi.noise_std[0], 0.3);
  EXPECT_EQ(c.mppi.noise_std[1], ControllerConfig{}.mppi.noise_std[1]);
  EXPECT_EQ(c.engine.precision, Precision::kBf16);
  EXPECT_EQ(c.adaptation.method, adapt::EstimatorMethod::kSlidingWindow);
  EXPECT_EQ(c.adapt_max_gap_periods, 3.0);
  EXPECT_TRUE(c.adaptation.change_detection.enabled);
  EXPECT_EQ(c.adaptation.change_detection.threshold, 9.0);
  EXPECT_FALSE(c.recovery.enabled);
}

TEST(ControllerConfig, UnknownKeysNameFileLineAndKey) {
  const std::string e = ErrorOf("controller:\n  batch_size: 10\n  batchsize: 20\n");
  EXPECT_NE(e.find("test.yaml:3"), std::string::npos) << e;
  EXPECT_NE(e.find("unknown key 'controller.batchsize'"), std::string::npos) << e;
  EXPECT_NE(e.find("batch_size"), std::string::npos) << e;  // the known keys are listed
  EXPECT_NE(ErrorOf("planner: {}\n").find("unknown key 'planner'"), std::string::npos);
  EXPECT_NE(ErrorOf("adaptation:\n  change_detection:\n    treshold: 3\n")
                .find("unknown key 'adaptation.change_detection.treshold'"),
            std::string::npos);
}

TEST(ControllerConfig, BadValuesNameTheKeyAndTheRule) {
  std::string e = ErrorOf("controller:\n  batch_size: many\n");
  EXPECT_NE(e.find("test.yaml:2"), std::string::npos) << e;
  EXPECT_NE(e.find("controller.batch_size': 'many' is not an integer"), std::string::npos) << e;
  e = ErrorOf("rollout:\n  precision: fp16\n");
  EXPECT_NE(e.find("rollout.precision"), std::string::npos) << e;
  EXPECT_NE(e.find("fp32, bf16"), std::string::npos) << e;
  e = ErrorOf("adaptation:\n  max_gap_periods: 0.5\n");
  EXPECT_NE(e.find("adapt_max_gap_periods"), std::string::npos) << e;
  e = ErrorOf("controller:\n  temperature: -1\n");
  EXPECT_NE(e.find("temperature"), std::string::npos) << e;
  // Cross-object: the engine must hold the batch.
  e = ErrorOf("controller:\n  batch_size: 300\nrollout:\n  max_samples: 200\n");
  EXPECT_NE(e.find("engine.max_samples = 200"), std::string::npos) << e;
  EXPECT_NE(ErrorOf("controller: [1, 2]\n").find("must be a mapping"), std::string::npos);
  EXPECT_NE(ErrorOf("controller:\n  batch_size: [1]\n").find("single value"), std::string::npos);
  EXPECT_NE(ErrorOf("controller: {batch_size: 10\n").find("test.yaml:"), std::string::npos);
}

// YAML that reads differently from how it looks is refused, naming file, line and key.
TEST(ControllerConfig, DuplicateKeysSecondDocumentsAndTagsAreRefused) {
  std::string e = ErrorOf("controller:\n  batch_size: 10\n  batch_size: 500\n");
  EXPECT_NE(e.find("test.yaml:3: field 'controller.batch_size': duplicate key (first given on line 2)"),
            std::string::npos)
      << e;
  e = ErrorOf("controller:\n  batch_size: 10\nrollout: {}\ncontroller:\n  time_steps: 5\n");
  EXPECT_NE(e.find("test.yaml:4: field 'controller': duplicate key"), std::string::npos) << e;
  e = ErrorOf("controller:\n  batch_size: 10\n---\ncontroller:\n  batch_size: 20\n");
  EXPECT_NE(e.find("a second YAML document"), std::string::npos) << e;
  e = ErrorOf("controller:\n  batch_size: !!str 16\n");
  EXPECT_NE(e.find("test.yaml:2: field 'controller.batch_size': explicit YAML tags (!!str)"), std::string::npos) << e;
  e = ErrorOf("controller:\n  batch_size: \"16\"\n");
  EXPECT_NE(e.find("test.yaml:2: key 'controller.batch_size': '16' is quoted (a string), not an integer"),
            std::string::npos)
      << e;
  EXPECT_NE(ErrorOf("critics:\n  smoothness: {weight: 0.5, weight: 0.9}\n").find("duplicate key"), std::string::npos);
}

TEST(ControllerConfig, CriticsMergeByNameIntoTheDefaults) {
  const ControllerConfig c = ParseControllerConfig(R"(
critics:
  speed: {enabled: false}
  goal:
    weight: 5
    geodesic: false
)",
                                                   "<string>");
  const auto list = CriticSet::FromJson(c.critics).ToJson()["critics"];
  const auto defaults = CriticSet::FromJson(CriticSet::DefaultConfig()).ToJson()["critics"];
  ASSERT_EQ(list.size(), defaults.size());
  for (std::size_t i = 0; i < list.size(); ++i) EXPECT_EQ(list[i]["name"], defaults[i]["name"]);  // order kept
  EXPECT_EQ(list[0]["weight"], 5.0);
  EXPECT_EQ(list[0]["geodesic"], false);
  EXPECT_EQ(list[3]["name"], "speed");
  EXPECT_EQ(list[3]["enabled"], false);
  EXPECT_EQ(list[1], defaults[1]);

  std::string e = ErrorOf("critics:\n  goal:\n    wieght: 2\n");
  EXPECT_NE(e.find("test.yaml:2"), std::string::npos) << e;
  EXPECT_NE(e.find("critics.goal"), std::string::npos) << e;
  EXPECT_NE(e.find("wieght"), std::string::npos) << e;
  e = ErrorOf("critics:\n  golf: {weight: 1}\n");
  EXPECT_NE(e.find("golf"), std::string::npos) << e;
}

TEST(ControllerConfig, ToYamlReadsBackToTheSameConfig) {
  ControllerConfig c;
  c.mppi.num_samples = 512;
  c.mppi.temperature = 0.123456789;
  c.mppi.noise_std = {0.7, 0.1};
  c.engine.precision = Precision::kBf16;
  c.engine.max_samples = 600;
  c.adaptation.min_eigenvalue = 3.3e-9;
  c.adaptation.low_excitation = adapt::LowExcitationPolicy::kHoldLastGood;
  c.recovery.backoff_time_s = 2.5;
  c.adapt_max_gap_periods = 2.25;
  c.critics = ParseControllerConfig("critics:\n  smoothness: {weight: 0.7}\n", "<s>").critics;
  const ControllerConfig back = ParseControllerConfig(ToYaml(c), "<yaml>");
  EXPECT_EQ(ToJson(back), ToJson(c)) << ToYaml(c);
  EXPECT_EQ(ToYaml(back), ToYaml(c));
}

// A config file's content is an invalid input file (InputError, exit status 1 in the CLI),
// with the same file:line text as ParseControllerConfig's OptionsError; devices and files
// above 1 MiB are refused before yaml-cpp sees them.
TEST(ControllerConfig, FileErrorsAreInputErrorsAndTheSizeIsBounded) {
  const auto dir = std::filesystem::temp_directory_path() / ("terrafe_config_file_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto bad = dir / "bad.yaml";
  std::ofstream(bad) << "controller:\n  batch_size: 10\n  batchsize: 20\n";
  try {
    (void)LoadControllerConfig(bad);
    FAIL() << "accepted";
  } catch (const InputError& e) {
    EXPECT_EQ(e.file(), bad.string());
    EXPECT_EQ(e.line(), 3u);
    EXPECT_EQ(std::string(e.what()).rfind(bad.string() + ":3: unknown key 'controller.batchsize' (known: batch_size", 0),
              0u)
        << e.what();
  }
  std::ofstream(bad) << "controller:\n  batch_size: 0\n";
  EXPECT_THROW((void)LoadControllerConfig(bad), InputError);  // IsValid's error, of the file
  const auto big = dir / "big.yaml";
  std::ofstream(big) << "# " << std::string(kMaxControllerConfigBytes, 'x') << "\n";
  try {
    (void)LoadControllerConfig(big);
    FAIL() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("a controller config is at most 1048576 bytes"), std::string::npos)
        << e.what();
  }
  try {
    (void)LoadControllerConfig("/dev/zero");
    FAIL() << "accepted";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/zero: not a regular file"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace terrafe::control
