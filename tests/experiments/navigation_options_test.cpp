// NavigationOptions range validation (issue 12 C.16): values that used to overflow the
// step count (and count a trial that never drove as collision-free) or hang are refused.
#include <cmath>
#include <filesystem>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"
#include "terrafe/experiments/navigation.h"
#include "terrafe/models/runtime_model.h"
#include "../control/rollout_engine_test_util.h"

#include <fstream>
#include <nlohmann/json.hpp>

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;

nlohmann::json ReadJson(const fs::path& file) {
  std::ifstream in(file);
  return nlohmann::json::parse(in);
}

template <typename Change>
std::string ErrorFor(Change change) {
  NavigationOptions o;
  change(o);
  std::string error;
  EXPECT_FALSE(o.IsValid(&error));
  return error;
}

TEST(NavigationOptions, DefaultsAreValid) {
  std::string error;
  EXPECT_TRUE(NavigationOptions{}.IsValid(&error)) << error;
}

TEST(NavigationOptions, TimeLimitsThatOverflowTheStepCountAreRefused) {
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.max_time_s = 1e10; })
                .find("NavigationOptions.max_time_s = 1e+10: must be in (0, 86400] s"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.max_time_s = std::numeric_limits<double>::infinity(); })
                .find("NavigationOptions.max_time_s = inf"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.max_time_s = std::nan(""); }).find("max_time_s = nan"),
            std::string::npos);
  // dt_s 1e-300: the MPPI options say so, and the step count would not fit an int.
  const std::string tiny = ErrorFor([](NavigationOptions& o) { o.mppi.dt_s = 1e-300; });
  EXPECT_NE(tiny.find("MppiOptions.dt_s = 1e-300"), std::string::npos) << tiny;
  EXPECT_NE(tiny.find("NavigationOptions.max_time_s / mppi.dt_s = 8e+301"), std::string::npos) << tiny;
  // Each value in range, the product not: one day at 0.1 ms is 8.64e8 steps.
  const std::string steps = ErrorFor([](NavigationOptions& o) {
    o.max_time_s = 86400.0;
    o.mppi.dt_s = 1e-4;
  });
  EXPECT_NE(steps.find("NavigationOptions.max_time_s / mppi.dt_s = 8.64e+08: must be <= 10000000 control steps"),
            std::string::npos)
      << steps;
}

TEST(NavigationOptions, TrialsSamplesAndIterationsAreBounded) {
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.trials = 0; }).find("NavigationOptions.trials = 0"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.trials = 100'001; }).find("NavigationOptions.trials = 100001"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.mppi.num_iterations = 100000; }).find("num_iterations = 100000"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.mppi.num_samples = 0; }).find("num_samples = 0"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.mppi.horizon = 1'000'000; }).find("horizon = 1000000"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.oracle_samples = 20'000'000; }).find("oracle_samples = 20000000"),
            std::string::npos);
}

TEST(NavigationOptions, FirstTrialIsBounded) {
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.first_trial = -1; }).find("NavigationOptions.first_trial = -1"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) {
              o.trials = 10;
              o.first_trial = NavigationOptions::kMaxTrials - 9;
            }).find("first_trial = 99991: must be in [0, 100000 - trials]"),
            std::string::npos);
  NavigationOptions last;
  last.trials = 10;
  last.first_trial = NavigationOptions::kMaxTrials - 10;
  EXPECT_TRUE(last.IsValid(nullptr));
}

// A block of trials run on its own (one reproduce job) gives exactly the trials of the whole
// run: trial i keeps seed + i, its world, its MPPI noise and its file names.
TEST(NavigationBlocks, ABlockOfTrialsRunAloneMatchesThoseTrialsOfTheWholeRun) {
  NavigationOptions o;
  o.model = "unicycle";
  o.trials = 3;
  o.seed = 100;
  o.mppi.num_samples = 16;
  o.mppi.horizon = 8;
  o.max_time_s = 1.5;
  o.num_threads = 1;
  o.plot_rollouts = 0;
  const fs::path root = fs::path(testing::TempDir()) / "terrafe_navigation_blocks";
  fs::remove_all(root);
  const NavigationRun whole = RunNavigation(o, root / "whole");
  o.first_trial = 1;
  o.trials = 2;
  const NavigationRun block = RunNavigation(o, root / "block");
  ASSERT_EQ(whole.trials.size(), 3u);
  ASSERT_EQ(block.trials.size(), 2u);
  for (int i = 0; i < 2; ++i) {
    const TrialResult& a = whole.trials[i + 1];
    const TrialResult& b = block.trials[i];
    EXPECT_EQ(b.trial, i + 1);
    EXPECT_EQ(b.seed, 101u + i);
    EXPECT_EQ(a.seed, b.seed);
    EXPECT_EQ(a.waypoints_reached, b.waypoints_reached);
    EXPECT_EQ(a.collisions, b.collisions);
    EXPECT_DOUBLE_EQ(a.time_s, b.time_s);
    EXPECT_DOUBLE_EQ(a.path_length_m, b.path_length_m);
    EXPECT_DOUBLE_EQ(a.peak_lateral_mps, b.peak_lateral_mps);
    EXPECT_GT(b.path_length_m, 0.2);  // it drove (from rest, 1.5 s)
  }
  // The block's files carry the trials' own numbers (no trial_00 of its own).
  EXPECT_TRUE(fs::exists(root / "block" / "plots" / "trial_01.dat"));
  EXPECT_TRUE(fs::exists(root / "block" / "plots" / "trial_02.dat"));
  EXPECT_FALSE(fs::exists(root / "block" / "plots" / "trial_00.dat"));
  EXPECT_EQ(ReadJson(root / "block" / "config.json").at("first_trial"), 1);
}

// Issue 14.4: the estimator and the uncertainty-aware clearance are checked by name.
TEST(NavigationOptions, EstimatorAndUncertaintyAreCheckedByName) {
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.estimator = "fe-magic"; })
                .find("NavigationOptions.estimator = fe-magic: must be empty (the controller's window LS / RLS), "
                      "fe-bayes, fe-kalman or fe-rollout"),
            std::string::npos);
  // fe-rollout keeps no coefficient covariance: no uncertainty-aware clearance with it.
  EXPECT_NE(ErrorFor([](NavigationOptions& o) {
              o.estimator = "fe-rollout";
              o.prior_logs = "logs";
              o.uncertainty.clearance_sigmas = 2.0;
            }).find("clearance_sigmas = 2: > 0 needs an estimator with a coefficient covariance"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.rollout.refit_every = 0; }).find("RolloutRefitSchedule.refit_every = 0"),
            std::string::npos);
  // Its options enter config.json only when it runs.
  EXPECT_FALSE(ToJson(NavigationOptions{}).contains("rollout"));
  NavigationOptions rollout;
  rollout.estimator = "fe-rollout";
  EXPECT_EQ(ToJson(rollout).at("rollout"),
            (nlohmann::json{{"refit_every", 10}, {"horizon_steps", 20}, {"iterations", 3}}));
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.estimator = "fe-bayes"; }).find("needs prior_logs"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.uncertainty.clearance_sigmas = 2.0; })
                .find("NavigationOptions.uncertainty.clearance_sigmas = 2: > 0 needs an estimator with a coefficient "
                      "covariance"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.uncertainty.perturbation = -1.0; })
                .find("UncertaintyOptions.perturbation = -1"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.bayes_forgetting = 1.5; }).find("bayes_forgetting = 1.5"),
            std::string::npos);
  NavigationOptions ok;
  ok.estimator = "fe-bayes";
  ok.prior_logs = "logs";
  ok.uncertainty.clearance_sigmas = 2.0;
  std::string error;
  EXPECT_TRUE(ok.IsValid(&error)) << error;
  // The controller config carries it, and back.
  const control::ControllerConfig c = MakeControllerConfig(ok);
  EXPECT_EQ(c.uncertainty.clearance_sigmas, 2.0);
  NavigationOptions back;
  ApplyControllerConfig(c, &back);
  EXPECT_EQ(back.uncertainty.clearance_sigmas, 2.0);
}

TEST(NavigationOptions, RunNavigationRefusesBeforeWritingAnything) {
  NavigationOptions o;
  o.max_time_s = 1e10;
  const auto out = std::filesystem::path(testing::TempDir()) / "terrafe_nav_refused";
  std::filesystem::remove_all(out);
  EXPECT_THROW(RunNavigation(o, out), OptionsError);
  EXPECT_FALSE(std::filesystem::exists(out));
}

// navigate loads the runtime model the way a robot does and starts the FE from the prior
// α training stored in it; --prior-logs (when given) must hold logs, and replaces it.
TEST(Navigation, StartsTheFunctionEncoderFromTheRuntimeModelsPrior) {
  const auto root = std::filesystem::path(testing::TempDir()) / "terrafe_nav_prior";
  std::filesystem::remove_all(root);
  models::ModelConfig config = models::ModelConfig::PaperFunctionEncoder();
  config.hidden = {16, 16};
  const models::BasisSet bases = control::test::RandomBasisSet(config, 7);
  const models::ModelPrior prior{{0.5, -0.25, 0.125, 0.0, 1.0, 2.0, -1.0, 0.75}, {"scene0", "scene2"}};
  models::WriteRuntimeModel(root / "model", bases, 12, prior);

  NavigationOptions o;
  o.model = (root / "model").string();
  o.trials = 1;
  o.max_time_s = 0.3;
  o.mppi.num_samples = 16;
  o.mppi.horizon = 5;
  o.plot_every_steps = 1000;
  const NavigationRun run = RunNavigation(o, root / "out");
  ASSERT_EQ(run.trials.size(), 1u);
  std::ifstream in(root / "out" / "config.json");
  const auto written = nlohmann::json::parse(in);
  EXPECT_EQ(written.at("fe_prior").get<std::vector<double>>(), prior.alpha);
  EXPECT_NE(written.at("fe_prior_source").get<std::string>().find("the model's prior"), std::string::npos);
  EXPECT_EQ(written.at("model_loaded_from").get<std::string>(), "runtime model");

  o.prior_logs = root / "no-logs-here";
  EXPECT_THROW(RunNavigation(o, root / "out2"), Error);
  std::filesystem::remove_all(root);
}

// `--plot-rollouts 1e8` used to end in std::bad_alloc and `--trees 1e9` to hang.
TEST(NavigationOptions, PlotRolloutsAndTreesAreBounded) {
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.plot_rollouts = 100'000'000; })
                .find("NavigationOptions.plot_rollouts = 100000000: must be in [0, 1000]"),
            std::string::npos);
  EXPECT_NE(ErrorFor([](NavigationOptions& o) { o.forest.num_trees = 1'000'000'000; })
                .find("ForestOptions.num_trees = 1000000000"),
            std::string::npos);
}

}  // namespace
}  // namespace terrafe::experiments
