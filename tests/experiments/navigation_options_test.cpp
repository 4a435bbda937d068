// NavigationOptions range validation (issue 12 C.16): values that used to overflow the
// step count (and count a trial that never drove as collision-free) or hang are refused.
#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>

#include <gtest/gtest.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/hash.h"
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

// A runtime model that is there but fails to load is an error with its own reason, never a
// silent fall-back to the LibTorch checkpoint beside it (and its uniform 1/k prior).
TEST(Navigation, ARuntimeModelThatFailsToLoadIsAnErrorWithItsReason) {
  const auto root = std::filesystem::path(testing::TempDir()) / "terrafe_nav_broken_model";
  std::filesystem::remove_all(root);
  models::ModelConfig config = models::ModelConfig::PaperFunctionEncoder();
  config.hidden = {16, 16};
  const models::BasisSet bases = control::test::RandomBasisSet(config, 7);
  NavigationOptions o;
  o.model = (root / "model").string();
  o.trials = 1;
  o.max_time_s = 0.2;
  o.mppi.num_samples = 16;
  o.mppi.horizon = 5;
  o.plot_rollouts = 0;
  const auto weights = [&] {
    for (const auto& entry : std::filesystem::directory_iterator(root / "model")) {
      if (entry.path().extension() == ".bin") return entry.path();
    }
    return std::filesystem::path();
  };
  const auto expect_error = [&](const std::string& reason) {
    try {
      RunNavigation(o, root / "out");
      ADD_FAILURE() << "navigate ran on a broken runtime model";
    } catch (const models::RuntimeModelError& e) {
      EXPECT_NE(std::string(e.what()).find(reason), std::string::npos) << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << "not the runtime model's error: " << e.what();
    }
    EXPECT_FALSE(std::filesystem::exists(root / "out" / "trials.csv"));
  };
  // A flipped byte (SHA-256 mismatch), with a LibTorch manifest beside it.
  models::WriteRuntimeModel(root / "model", bases, 12, {});
  WriteFileAtomically(root / "model" / "manifest.json", "{\"format\": \"terrafe-checkpoint\"}\n");
  {
    std::string bytes = ReadFile(weights());
    bytes[bytes.size() / 2] ^= 0x01;
    WriteFileAtomically(weights(), bytes);
  }
  expect_error("corrupted or tampered with");
  // A NaN weight under a matching hash.
  {
    std::string bytes = ReadFile(weights());
    const float nan = std::numeric_limits<float>::quiet_NaN();
    std::memcpy(bytes.data() + 4 * 3, &nan, sizeof nan);
    WriteFileAtomically(weights(), bytes);
    auto manifest = ReadJson(root / "model" / models::kRuntimeManifestName);
    manifest["weights_sha256"] = Sha256Hex(bytes);
    WriteFileAtomically(root / "model" / models::kRuntimeManifestName, manifest.dump());
  }
  expect_error("non-finite weight");
  std::filesystem::remove_all(root);
}

// "Collision-free" counts the trials that reached every waypoint without a collision; a
// model that never moved is neither, and the summary says so.
TEST(Navigation, TrialsThatNeverFinishedAreNotCollisionFree) {
  NavigationRun run;
  run.label = "still";
  run.options.trials = 2;
  for (int i = 0; i < 2; ++i) {
    TrialResult t;
    t.trial = i;
    t.num_waypoints = 3;
    t.safe_stops = 800;
    t.time_s = 80.0;
    t.end_reason = "time limit";
    run.trials.push_back(t);
  }
  EXPECT_FALSE(CollisionFree(run.trials[0]));
  EXPECT_TRUE(NeverMoved(run.trials[0]));
  const std::string table = FormatNavigationSummary({run});
  EXPECT_EQ(table.find("(100 %)"), std::string::npos) << table;
  EXPECT_NE(table.find("time-outs"), std::string::npos) << table;
  EXPECT_NE(table.find("safe-stop steps"), std::string::npos) << table;
  EXPECT_NE(table.find("| 2 | 0 (0 %) | 2 | 0 (0 %) | 0/6 | 0 |"), std::string::npos) << table;

  // A run too short to move: summary.md warns, trials.csv's collision_free is 0.
  NavigationOptions o;
  o.trials = 1;
  o.max_time_s = 0.1;
  o.mppi.num_samples = 16;
  o.mppi.horizon = 5;
  o.num_threads = 1;
  o.plot_rollouts = 0;
  const auto out = std::filesystem::path(testing::TempDir()) / "terrafe_nav_never_moved";
  std::filesystem::remove_all(out);
  const NavigationRun short_run = RunNavigation(o, out);
  ASSERT_EQ(short_run.trials.size(), 1u);
  EXPECT_TRUE(NeverMoved(short_run.trials[0]));
  EXPECT_NE(ReadFile(out / "summary.md").find("never moved"), std::string::npos) << ReadFile(out / "summary.md");
  const std::string csv = ReadFile(out / "trials.csv");
  EXPECT_NE(csv.find(",0,0,0,0.10,"), std::string::npos) << csv;  // collisions, collision_free, completed, time
  std::filesystem::remove_all(out);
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
