// Issue 12 library-side fixes: gnuplot without a shell, quoting, no-data plots, the
// trainer presets, scene roles and claims for user logs, adapt-switch refusals, user
// terrains in collect.
#include <filesystem>
#include <limits>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/experiments/adapt_switch.h"
#include "terrafe/experiments/collect.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/plotting.h"
#include "terrafe/experiments/reproduce.h"
#include "terrafe/experiments/subprocess.h"
#include "terrafe/experiments/training.h"
#include "test_support.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

fs::path FreshDir(const std::string& name) {
  const fs::path dir = terrafe::testing::TempRoot() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

bool HaveGnuplot() { return RunProcess({"gnuplot", "--version"}).exit_code == 0; }

TEST(Subprocess, PassesArgumentsVerbatimFeedsStdinAndReportsTheExitCode) {
  const auto echo = RunProcess({"printf", "%s|", "a b", "$(touch x)", "it's"});
  ASSERT_TRUE(echo.started);
  EXPECT_EQ(echo.exit_code, 0);
  EXPECT_EQ(echo.output, "a b|$(touch x)|it's|");
  const auto cat = RunProcess({"cat"}, std::string(200000, 'z'));  // larger than a pipe buffer
  EXPECT_EQ(cat.output.size(), 200000u);
  EXPECT_EQ(RunProcess({"sh", "-c", "exit 3"}).exit_code, 3);
  const auto missing = RunProcess({"terrafe-no-such-program"});
  EXPECT_FALSE(missing.started);
  EXPECT_FALSE(missing.start_error.empty());
}

TEST(Gnuplot, QuoteDoublesSingleQuotesAndRefusesLineBreaks) {
  EXPECT_EQ(GnuplotQuote("/tmp/a b/c.png"), "'/tmp/a b/c.png'");
  EXPECT_EQ(GnuplotQuote("/tmp/it's/$(x)`y`.png"), "'/tmp/it''s/$(x)`y`.png'");
  EXPECT_THROW(GnuplotQuote("a\nb"), Error);
}

// A quote and a command substitution in the output folder: the figure is drawn and
// nothing is executed (before the fix the quote broke the popen command line).
TEST(Gnuplot, PathWithAQuoteAndCommandSubstitutionRendersAndRunsNothing) {
  if (!HaveGnuplot()) GTEST_SKIP() << "no gnuplot";
  const fs::path root = FreshDir("gnuplot-quote");
  const fs::path dir = root / "it's $(touch INJECTED) `touch INJECTED2`";
  const std::string header = "step,wall_s,train_loss,mse_scene0,mse_scene1\n";
  WriteFileAtomically(dir / "run" / "metrics.csv", header + "10,1,0.1,1,2\n20,2,0.1,0.5,1\n");
  const fs::path png = dir / "curves.png";
  PlotTrainingCurves({dir / "run"}, {"FE's"}, png);
  EXPECT_GT(fs::file_size(png), 1000u);
  for (const fs::path where : {root, dir, fs::current_path()}) {
    EXPECT_FALSE(fs::exists(where / "INJECTED")) << where;
    EXPECT_FALSE(fs::exists(where / "INJECTED2")) << where;
  }
}

TEST(Gnuplot, AllNanDataIsReportedAsNoDataNotAsAGnuplotFailure) {
  const fs::path dir = FreshDir("plot-all-nan");
  OneStepSummary summary;
  summary.labels = {"FE"};
  summary.runs = {1};
  summary.scenes = {"scene0", "scene1"};
  summary.roles = {"in_distribution", "extrapolation"};
  const double nan = std::numeric_limits<double>::quiet_NaN();
  summary.median = summary.min = summary.max = {{nan}, {nan}};
  try {
    PlotErrorPerScene(summary, dir / "per_scene.png");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no finite data to plot"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find("gnuplot failed"), std::string::npos) << e.what();
  }
  WriteFileAtomically(dir / "run" / "metrics.csv", "step,wall_s,train_loss,mse_scene0\n10,1,0.1,nan\n");
  try {
    PlotTrainingCurves({dir / "run"}, {}, dir / "curves.png");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no finite data to plot"), std::string::npos) << e.what();
  }
}

TEST(TrainerPresets, OneDefinitionPerNameSharedByTrainAndReproduce) {
  EXPECT_EQ(TrainerPresetNames(), (std::vector<std::string>{"smoke", "quick", "paper"}));
  EXPECT_EQ(PresetTrainerOptions("fe", "smoke").steps, 40);
  EXPECT_EQ(PresetTrainerOptions("fe", "quick").steps, 300);
  EXPECT_EQ(PresetTrainerOptions("node", "quick").steps, 300);
  EXPECT_EQ(PresetTrainerOptions("fe", "paper").steps, 10000);
  EXPECT_EQ(PresetTrainerOptions("fe", "paper").functions_per_batch, 32);
  EXPECT_EQ(PresetTrainerOptions("fe", "paper").query_points, 1000);
  // reproduce's presets train the batch of the trainer preset of their name; paper also its
  // steps, curve points and engine (native) unchanged.
  const auto paper = ReproducePreset("paper");
  EXPECT_EQ(paper.trainer_preset, "paper");
  EXPECT_EQ(paper.train_steps, PresetTrainerOptions("fe", "paper").steps);
  EXPECT_EQ(paper.eval_every, PresetTrainerOptions("fe", "paper").eval_every);
  EXPECT_EQ(paper.train_engine, "");
  EXPECT_EQ(PresetTrainerOptions("fe", "paper").engine, train::TrainEngine::kNative);
  EXPECT_EQ(PresetTrainerOptions("node", "paper").engine, train::TrainEngine::kNative);
  // quick: the quick batch for 1500 steps (not train's 300) through the native engine, so that
  // `make demo` stays within ~10 minutes on an idle 2-core machine (README).
  const auto quick = ReproducePreset("quick");
  EXPECT_EQ(quick.trainer_preset, "quick");
  EXPECT_EQ(quick.train_steps, 1500);
  EXPECT_EQ(quick.eval_every, 100);
  EXPECT_EQ(quick.train_engine, "native");
  EXPECT_EQ(PresetTrainerOptions("fe", "quick").engine, train::TrainEngine::kLibTorch);  // `train --preset quick`
  EXPECT_THROW(PresetTrainerOptions("fe", "huge"), OptionsError);
}

TEST(SceneRoles, InDistributionOnlyWhenTrainedOnAndUserHeldOutScenes) {
  EXPECT_EQ(EvaluationRole("scene0", false, {}), "heldout");  // a paper training name, not trained on
  EXPECT_EQ(EvaluationRole("grass", true, {}), "in_distribution");
  EXPECT_EQ(EvaluationRole("scene5", false, {}), "interpolation");
  EXPECT_EQ(EvaluationRole("scene1", false, {}), "extrapolation");
  EXPECT_EQ(EvaluationRole("mud", false, {"mud", "snow"}), "heldout");
  EXPECT_EQ(EvaluationRole("scene1", false, {"mud", "snow"}), "other");
  EXPECT_EQ(EvaluationRole("mud", true, {"snow"}), "in_distribution");
}

TEST(SceneRoles, ClaimsUseTheUsersHeldOutScenes) {
  auto scene = [](const std::string& name, const std::string& role, double fe, double node) {
    return json{{"scene", name}, {"role", role}, {"median", {{"FE", fe}, {"NODE", node}}}};
  };
  const json eval = {{"labels", {"FE", "NODE"}},
                     {"scenes",
                      {scene("grass", "in_distribution", 1e-4, 2e-4), scene("mud", "heldout", 1e-4, 5e-4),
                       scene("snow", "heldout", 6e-4, 5e-4), scene("scene1", "other", 1e-4, 9e-4)}}};
  const auto claims = EvaluateClaims(eval, json(), json(), json());
  ASSERT_GE(claims.size(), 3u);
  EXPECT_EQ(claims[1].verdict, "not run");
  EXPECT_NE(claims[1].measured.find("no interpolation scene"), std::string::npos) << claims[1].measured;
  EXPECT_NE(claims[2].paper.find("mud, snow"), std::string::npos) << claims[2].paper;
  EXPECT_NE(claims[2].measured.find("mud: FE 1.00e-04 vs NODE 5.00e-04"), std::string::npos) << claims[2].measured;
  EXPECT_EQ(claims[2].measured.find("scene1"), std::string::npos) << claims[2].measured;
  EXPECT_EQ(claims[2].verdict, "does not hold on snow");
}

TEST(SceneRoles, ReproduceRefusesAHeldOutTrainingScene) {
  auto config = ReproducePreset("quick");
  config.train_scenes = {"grass", "mud"};
  config.heldout_scenes = {"mud"};
  std::string error;
  EXPECT_FALSE(config.IsValid(&error));
  EXPECT_NE(error.find("'mud' is also a training scene"), std::string::npos) << error;
  config.heldout_scenes = {"snow"};
  EXPECT_TRUE(config.IsValid(&error)) << error;
}

data::TransitionSet Segment(const std::string& scene, double start, double end, double dt = 0.1) {
  data::TransitionSet set;
  set.scene = scene;
  set.start_time = start;
  set.end_time = end;
  for (double t = start; t + dt <= end + 1e-9; t += dt) {
    data::Transition tr;
    tr.time = t;
    tr.dt = dt;
    set.transitions.push_back(tr);
  }
  return set;
}

TEST(AdaptSwitch, ShortSwitchesAreNotMeasurableAndSayWhy) {
  SwitchExperimentOptions options;
  options.train_until_s = 30.0;
  const std::vector<data::TransitionSet> sets = {Segment("scene0", 0, 30), Segment("scene1", 30, 60),
                                                 Segment("scene0", 60, 66), Segment("scene1", 66, 100)};
  const auto switches = FindSwitches(sets, options);
  ASSERT_EQ(switches.size(), 3u);
  EXPECT_TRUE(switches[0].not_measurable.empty());
  EXPECT_DOUBLE_EQ(switches[1].time, 60.0);
  EXPECT_NE(switches[1].not_measurable.find("6.0 s to the next switch, shorter than settle 10.0 s"), std::string::npos)
      << switches[1].not_measurable;
  EXPECT_TRUE(switches[2].not_measurable.empty());
  EXPECT_NO_THROW(CheckSwitchLogMeasurable(sets, options));
}

TEST(AdaptSwitch, RefusesLogsWithNothingToMeasure) {
  SwitchExperimentOptions options;
  options.train_until_s = 30.0;
  auto message = [&](const std::vector<data::TransitionSet>& sets) {
    try {
      CheckSwitchLogMeasurable(sets, options);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("(accepted)");
  };
  // No switch at all (a log of one terrain).
  options.train_until_s = 150.0;
  EXPECT_NE(message({Segment("scene0", 0, 120)}).find("no terrain switch at or after --train-until 150.0 s"),
            std::string::npos);
  options.train_until_s = 30.0;
  // Switches only before --train-until.
  EXPECT_NE(message({Segment("scene0", 0, 10), Segment("scene1", 10, 120)}).find("its switches: 10.0 s"),
            std::string::npos);
  // Every switch too short to settle.
  EXPECT_NE(message({Segment("scene0", 0, 30), Segment("scene1", 30, 35)}).find("no switch after --train-until"),
            std::string::npos);
  // Nothing ends by --train-until: no training data.
  options.train_until_s = 5.0;
  EXPECT_NE(message({Segment("scene0", 0, 30), Segment("scene1", 30, 60)}).find("nothing to train"),
            std::string::npos);
}

TEST(AdaptSwitch, TableSkipsUnmeasurableSwitchesAndCountsThem) {
  SwitchExperimentResult result;
  SwitchRecovery ok;
  ok.bases = "log-fe";
  ok.method = "rls-0.95";
  ok.switch_time = 30;
  ok.to_scene = "scene1";
  ok.recovery_s = 1.5;
  SwitchRecovery skipped = ok;
  skipped.switch_time = 60;
  skipped.not_measurable = "6.0 s to the next switch";
  result.recoveries = {ok, skipped};
  SwitchExperimentResult::MethodSummary summary;
  summary.bases = "log-fe";
  summary.method = "rls-0.95";
  summary.mean_recovery_s = 1.5;
  summary.measured_switches = 1;
  summary.unmeasurable_switches = 1;
  result.summaries = {summary};
  const std::string table = FormatSwitchTable(result);
  EXPECT_NE(table.find("not measurable (6.0 s to the next switch)"), std::string::npos) << table;
  EXPECT_NE(table.find("1 switch(es) not measurable, left out"), std::string::npos) << table;
  EXPECT_EQ(table.find("nan"), std::string::npos) << table;
  EXPECT_EQ(table.find("inf"), std::string::npos) << table;
}

TEST(UserTerrains, CollectChecksEveryNameFirstAndUsesTheFile) {
  const fs::path dir = FreshDir("user-terrains");
  CollectRequest request;
  request.scenes = {"scene0", "scene9"};
  request.out = dir / "out";
  request.show_progress = false;
  try {
    CollectScenes(request);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("scene9"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "out")) << "nothing is written before every name is checked";

  const fs::path file = fs::path(TERRAFE_SOURCE_DIR) / "configs" / "terrains" / "mixed_user_terrains.json";
  EXPECT_EQ(TerrainFileNames(file), (std::vector<std::string>{"wet_grass", "scene1"}));
  EXPECT_EQ(TerrainFileNames(fs::path(TERRAFE_SOURCE_DIR) / "configs" / "terrains" / "gravel.json"),
            (std::vector<std::string>{"gravel"}));
  request.scenes = {"wet_grass"};
  request.base.terrain_config = file.string();
  request.minutes = 0.05;
  const auto written = CollectScenes(request);
  ASSERT_EQ(written.size(), 1u);
  const auto config = json::parse(ReadFile(written[0] / "collect_config.json"));
  const auto expected = TerrainParamsToJson(sim::Blend(sim::Pavement(), sim::Ice(), 0.6));
  EXPECT_EQ(config.at("terrain_params"), expected);
  EXPECT_TRUE(fs::exists(written[0] / "odom.csv"));
}

}  // namespace
}  // namespace terrafe::experiments
