#include "terrafe/experiments/kstep_eval.h"
#include "rollout_test_support.h"
#include "test_support.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "terrafe/adapt/estimators.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/models/transition_batch.h"
#include "terrafe/models/unicycle.h"
#include "terrafe/models/zero_change.h"

namespace terrafe::experiments {
namespace {

namespace fs = std::filesystem;
using models::BasisSet;
using testing::GeneratedLog;

BasisSet Node(float gain) { return testing::VehicleNode(gain); }
BasisSet Fe(float gain) { return testing::VehicleFe(gain); }

KStepOptions SmallOptions() {
  KStepOptions options;
  options.scenes = {"sceneA"};
  options.horizon_steps = 20;
  options.rollouts_per_model = 12;
  options.example_transitions = 15;
  return options;
}

TEST(KStepEval, ExactModelGivesZeroErrorAndFeRecoversItFromExamples) {
  const auto sets = GeneratedLog(Node(2.0f), {120, 80});
  KStepOptions options = SmallOptions();
  options.ridge_lambda = 1e-12;  // the generator is in the FE's span: no shrinkage wanted
  const auto result = RunKStepEval({Node(2.0f), Fe(2.0f)}, {"NODE", "FE"}, sets, options);
  ASSERT_EQ(result.curves.size(), 2u);
  const auto* node = result.Find("NODE", "sceneA");
  const auto* fe = result.Find("FE", "sceneA");
  ASSERT_NE(node, nullptr);
  ASSERT_NE(fe, nullptr);
  EXPECT_EQ(node->rollouts, 12);
  ASSERT_EQ(node->median.size(), 20u);
  EXPECT_EQ(node->p90.back(), 0.0);  // the same computation as the generator, bit for bit
  EXPECT_LT(fe->p90.back(), 1e-12);
  EXPECT_EQ(fe->diverged, 0);
  EXPECT_NEAR(result.nominal_dt, 0.1, 0.01);
}

// A log the kinematic unicycle generates exactly (from the wavy commands, dt 0.1 s).
std::vector<data::TransitionSet> UnicycleLog(int n) {
  const models::UnicycleModel unicycle;
  data::TransitionSet set;
  set.source = "unicycle-run";
  set.scene = "sceneA";
  StateArray x{1.0, -2.0, 0.3, 0.5, 0.0, 0.0};
  for (int i = 0; i < n; ++i) {
    data::Transition t;
    t.time = 0.1 * i;
    t.state = x;
    t.command = testing::WavyCommands(i);
    t.dt = 0.1;
    const auto dx = unicycle.Predict(models::ToModelBatch({t}));
    for (int c = 0; c < kStateDim; ++c) t.delta[c] = dx(0, c);
    x = ApplyBodyFrameDelta(x, t.delta);
    set.transitions.push_back(t);
  }
  set.start_time = 0.0;
  set.end_time = 0.1 * n;
  return {set};
}

TEST(KStepEval, BaselinesAreScoredOnTheFirstModelsWindowsUnderTheirNames) {
  const auto sets = UnicycleLog(150);
  KStepOptions options = SmallOptions();
  options.baselines = {KStepBaseline::kUnicycle, KStepBaseline::kZeroChange};
  const auto result = RunKStepEval({Node(2.0f)}, {"NODE"}, sets, options);
  const auto* unicycle = result.Find("unicycle", "sceneA");
  const auto* zero = result.Find("zero-change", "sceneA");
  ASSERT_NE(unicycle, nullptr);
  ASSERT_NE(zero, nullptr);
  EXPECT_EQ(unicycle->rollouts, 12);
  EXPECT_EQ(unicycle->p90.back(), 0.0);  // the generator itself, bit for bit
  EXPECT_GT(zero->median.back(), 1e-3);  // the commands change: holding the velocity is wrong
  EXPECT_EQ(unicycle->diverged + zero->diverged, 0);
  // The same windows as the model's.
  std::vector<double> model_starts, baseline_starts;
  for (const auto& r : result.rollouts) {
    if (r.label == "NODE") model_starts.push_back(r.start_time);
    if (r.label == "unicycle") {
      baseline_starts.push_back(r.start_time);
      EXPECT_EQ(r.model, -1);
    }
  }
  EXPECT_EQ(model_starts, baseline_starts);
  // Baselines alone are a valid evaluation; a model may not take a baseline's name.
  EXPECT_EQ(RunKStepEval(std::vector<models::BasisSet>{}, {}, sets, options).curves.size(), 2u);
  EXPECT_THROW(RunKStepEval({Node(2.0f)}, {"unicycle"}, sets, options), std::invalid_argument);
  options.baselines = {KStepBaseline::kUnicycle, KStepBaseline::kUnicycle};
  EXPECT_THROW(RunKStepEval({Node(2.0f)}, {"NODE"}, sets, options), OptionsError);
}

TEST(KStepEval, ZeroChangeHoldsTheBodyVelocityAndTheEstimatorPredictsTheSame) {
  data::Transition t;
  t.state = {4.0, 1.0, 0.2, 1.5, 0.3, 0.4};
  t.command = {0.0, 0.0};
  t.dt = 0.1;
  const auto dx = models::ZeroChangeModel().Predict(models::ToModelBatch({t}));
  StateArray delta;
  for (int c = 0; c < kStateDim; ++c) delta[c] = dx(0, c);
  const StateArray next = ApplyBodyFrameDelta(t.state, delta);
  EXPECT_NEAR(next[kVx], 1.5, 1e-15);
  EXPECT_NEAR(next[kVy], 0.3, 1e-15);
  EXPECT_EQ(next[kWz], 0.4);
  EXPECT_NEAR(next[kPsi], 0.2 + 0.04, 1e-15);
  const auto estimated = adapt::ZeroChangeEstimator().Predict(t.state, t.command, t.dt);
  for (int c = 0; c < kStateDim; ++c) EXPECT_EQ(estimated.mean[c], delta[c]) << c;
}

TEST(KStepEval, AffineEstimatorIsScoredUnderItsOwnLabelWithCoefficientsSummingToOne) {
  const auto sets = GeneratedLog(Node(2.0f), {120});
  KStepOptions options = SmallOptions();
  options.estimators = {KStepEstimator::kLeastSquares, KStepEstimator::kAffine};
  options.ridge_lambda = 1e-12;  // the generator is in the span: no shrinkage wanted
  const auto result = RunKStepEval({Fe(2.0f), Node(2.0f)}, {"FE", "NODE"}, sets, options);
  // The generator is basis 0 alone (α = [1, 0], affine): both fits recover it.
  const auto* ls = result.Find("FE", "sceneA");
  const auto* affine = result.Find("FE+affine", "sceneA");
  ASSERT_NE(ls, nullptr);
  ASSERT_NE(affine, nullptr);
  EXPECT_EQ(result.Find("NODE+affine", "sceneA"), nullptr);  // a neural ODE has no coefficients
  EXPECT_LT(affine->p90.back(), 1e-6);
  std::vector<std::vector<data::Transition>> examples(1, std::vector<data::Transition>(
                                                             sets[0].transitions.begin(), sets[0].transitions.begin() + 30));
  const auto alpha = FitWindowCoefficients(Fe(2.0f), examples, 1e-3, nullptr, /*affine=*/true);
  EXPECT_NEAR(alpha[0].sum(), 1.0, 1e-12);
  EXPECT_EQ(ParseKStepEstimator("affine"), KStepEstimator::kAffine);
  EXPECT_EQ(ToString(KStepEstimator::kAffine), "affine");
}

TEST(KStepEval, WrongModelAccumulatesPositiveNonDecreasingError) {
  const auto sets = GeneratedLog(Node(2.0f), {150});
  const auto result = RunKStepEval({Node(1.0f)}, {"NODE"}, sets, SmallOptions());
  ASSERT_EQ(result.rollouts.size(), 12u);
  for (const auto& r : result.rollouts) {
    ASSERT_EQ(r.accumulated.size(), 20u);
    EXPECT_GT(r.accumulated.front(), 0.0);
    for (std::size_t k = 1; k < r.accumulated.size(); ++k) EXPECT_GE(r.accumulated[k], r.accumulated[k - 1]);
    EXPECT_EQ(r.diverged_at, 0);
  }
  const auto& c = result.curves.front();
  for (std::size_t k = 0; k < c.median.size(); ++k) {
    EXPECT_LE(c.p10[k], c.median[k]);
    EXPECT_LE(c.median[k], c.p90[k]);
  }
  EXPECT_GT(c.median.back(), 10.0 * c.median.front());  // errors compound over the horizon
}

TEST(KStepEval, StateErrorWrapsHeadingAndAveragesSixComponents) {
  const StateArray predicted{1.0, 2.0, M_PI - 0.1, 1.0, 0.5, 0.2};
  const StateArray logged{0.0, 0.0, -M_PI + 0.1, 0.0, 0.0, 0.0};
  // Heading difference 2π − 0.2 wraps to −0.2.
  EXPECT_NEAR(StateSquaredError(predicted, logged), (1.0 + 4.0 + 0.04 + 1.0 + 0.25 + 0.04) / 6.0, 1e-12);
  StateArray bad = predicted;
  bad[kVx] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_TRUE(std::isinf(StateSquaredError(bad, logged)));
}

TEST(KStepEval, WindowsStayInsideSegmentsWithTheirPrecedingExamples) {
  // Segment 0: 30 transitions → starts 10..20 are eligible (10 examples before, 10 steps after);
  // segment 1 (15) is too short; segment 2 belongs to another scene.
  auto sets = GeneratedLog(Node(2.0f), {30, 15});
  auto other = GeneratedLog(Node(2.0f), {200}, "sceneB");
  sets.push_back(other.front());
  KStepOptions options = SmallOptions();
  options.horizon_steps = 10;
  options.example_transitions = 10;
  options.rollouts_per_model = 40;  // more than the 11 eligible windows: drawn with replacement
  const auto draws = DrawKStepRollouts(sets, "sceneA", options, 0);
  ASSERT_EQ(draws.size(), 40u);
  for (const auto& d : draws) {
    ASSERT_EQ(d.window.set, &sets[0]);
    EXPECT_GE(d.window.start, 10u);
    EXPECT_LE(d.window.start, 20u);
    ASSERT_EQ(d.examples.size(), 10u);
    for (std::size_t i = 0; i < 10; ++i) EXPECT_EQ(d.examples[i].time, sets[0].transitions[d.window.start - 10 + i].time);
  }
  // Elsewhere: examples from anywhere in the scene but never inside the window.
  options.examples = KStepExamples::kElsewhere;
  options.rollouts_per_model = 10;
  for (const auto& d : DrawKStepRollouts(sets, "sceneA", options, 3)) {
    const double t0 = d.window.set->transitions[d.window.start].time;
    const double t1 = d.window.set->transitions[d.window.start + 9].time;
    ASSERT_EQ(d.examples.size(), 10u);
    for (const auto& e : d.examples) EXPECT_TRUE(e.time < t0 || e.time > t1) << e.time;
  }
  // Distinct windows when there are enough of them.
  options.examples = KStepExamples::kPreceding;
  options.rollouts_per_model = 11;
  std::vector<std::size_t> starts;
  for (const auto& d : DrawKStepRollouts(sets, "sceneA", options, 0)) starts.push_back(d.window.start);
  std::sort(starts.begin(), starts.end());
  EXPECT_EQ(std::unique(starts.begin(), starts.end()), starts.end());
}

TEST(KStepEval, SameSeedSameRolloutsAndLabelsArePairedBySeedIndex) {
  const auto sets = GeneratedLog(Node(2.0f), {400});
  const std::vector<BasisSet> models{Node(1.0f), Node(1.5f), Node(1.0f), Node(1.5f)};
  const std::vector<std::string> labels{"A", "B", "A", "B"};
  const auto first = RunKStepEval(models, labels, sets, SmallOptions());
  const auto again = RunKStepEval(models, labels, sets, SmallOptions());
  ASSERT_EQ(first.rollouts.size(), 48u);
  for (std::size_t i = 0; i < first.rollouts.size(); ++i) {
    EXPECT_EQ(first.rollouts[i].start_time, again.rollouts[i].start_time);
    EXPECT_EQ(first.rollouts[i].accumulated, again.rollouts[i].accumulated);
  }
  auto starts = [&](const KStepResult& r, int model) {
    std::vector<double> out;
    for (const auto& x : r.rollouts) {
      if (x.model == model) out.push_back(x.start_time);
    }
    return out;
  };
  EXPECT_EQ(starts(first, 0), starts(first, 1));  // seed 0 of A and of B: same windows
  EXPECT_NE(starts(first, 0), starts(first, 2));  // seeds 0 and 1 of A: different windows
  EXPECT_EQ(first.Find("A", "sceneA")->rollouts, 24);
  EXPECT_EQ(first.Find("A", "sceneA")->models, 2);
  KStepOptions other = SmallOptions();
  other.seed = 7;
  EXPECT_NE(starts(RunKStepEval(models, labels, sets, other), 0), starts(first, 0));
}

TEST(KStepEval, DivergingModelIsCountedNotFatal) {
  const auto sets = GeneratedLog(Node(2.0f), {100});
  const auto result = RunKStepEval({Node(-60.0f)}, {"unstable"}, sets, SmallOptions());
  const auto& c = result.curves.front();
  EXPECT_EQ(c.diverged, c.rollouts);
  EXPECT_TRUE(std::isinf(c.median.back()));
  for (const auto& r : result.rollouts) {
    EXPECT_GT(r.diverged_at, 0);
    EXPECT_TRUE(std::isinf(r.accumulated.back()));
  }
}

TEST(KStepEval, RejectsBadOptionsMissingScenesAndShortSegments) {
  KStepOptions bad = SmallOptions();
  bad.horizon_steps = 0;
  bad.rollouts_per_model = 0;
  bad.ridge_lambda = 0.0;
  bad.scenes = {};
  std::string error;
  EXPECT_FALSE(bad.IsValid(&error));
  for (const char* field : {"horizon_steps", "rollouts_per_model", "ridge_lambda", "scenes"}) {
    EXPECT_NE(error.find(field), std::string::npos) << error;
  }
  const auto sets = GeneratedLog(Node(2.0f), {30, 25});
  EXPECT_THROW(RunKStepEval({Node(1.0f)}, {"N"}, sets, bad), OptionsError);
  KStepOptions missing = SmallOptions();
  missing.scenes = {"scene9"};
  try {
    RunKStepEval({Node(1.0f)}, {"N"}, sets, missing);
    FAIL() << "expected an error for an absent scene";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'scene9'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("sceneA"), std::string::npos) << e.what();
  }
  // 15 examples + 20 steps need 35 consecutive transitions; the longest segment has 30.
  try {
    RunKStepEval({Node(1.0f)}, {"N"}, sets, SmallOptions());
    FAIL() << "expected an error for short segments";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("sceneA"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("has 30"), std::string::npos) << e.what();
  }
  EXPECT_THROW(RunKStepEval({Node(1.0f)}, {"a", "b"}, sets, SmallOptions()), std::invalid_argument);
  EXPECT_EQ(ParseKStepExamples("elsewhere"), KStepExamples::kElsewhere);
  EXPECT_THROW(ParseKStepExamples("random"), std::invalid_argument);
}

TEST(KStepEval, WritesCsvTableAndPlot) {
  const auto sets = GeneratedLog(Node(2.0f), {150});
  KStepOptions options = SmallOptions();
  const auto result = RunKStepEval({Node(1.0f), Node(1.5f)}, {"FE", "NODE"}, sets, options);
  const fs::path dir = terrafe::testing::TempRoot() / "kstep_test";
  fs::remove_all(dir);
  WriteKStepCsv(dir / "kstep.csv", result);
  const std::string csv = ReadFile(dir / "kstep.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 1 + 2 * 20);
  EXPECT_EQ(csv.rfind("label,scene,role,step,time_s,median,p10,p90,rollouts,diverged\nFE,sceneA,heldout,1,", 0), 0u)
      << csv.substr(0, 200);
  WriteKStepRolloutsCsv(dir / "rollouts.csv", result);
  const std::string raw = ReadFile(dir / "rollouts.csv");
  EXPECT_EQ(std::count(raw.begin(), raw.end(), '\n'), 1 + 24);
  const std::string table = FormatKStepTable(result);
  EXPECT_NE(table.find("k=10"), std::string::npos) << table;  // 1 s at dt ≈ 0.1 s
  EXPECT_NE(table.find("k=20"), std::string::npos) << table;  // the horizon
  EXPECT_NE(table.find("NODE"), std::string::npos) << table;
  std::string error;
  const bool plotted = PlotKStep(dir / "kstep.png", result, &error);
  EXPECT_TRUE(fs::exists(dir / "kstep.gp"));
  const std::string dat = ReadFile(dir / "kstep.dat");
  EXPECT_NE(dat.find("# NODE sceneA\n"), std::string::npos);
  if (std::system("gnuplot --version > /dev/null 2>&1") != 0) GTEST_SKIP() << "no gnuplot";
  ASSERT_TRUE(plotted) << error;
  EXPECT_GT(fs::file_size(dir / "kstep.png"), 1000u);
  fs::remove_all(dir);
}

// A model that predicts no motion at all (a zero field): its position error at step k is
// the distance the logged robot travelled from the window start, its heading error the
// logged (wrapped) heading change — known from the log alone.
BasisSet StandStill() {
  models::ModelConfig config;
  config.kind = models::ModelKind::kNeuralOde;
  config.num_bases = 1;
  config.hidden = {8};
  return BasisSet(config, {models::testing::LinearFieldMlp(Eigen::Matrix<float, 6, 6>::Zero(),
                                                           Eigen::Matrix<float, 6, 2>::Zero())});
}

TEST(KStepEval, PositionAndHeadingErrorsOfAStandStillModelAreTheLoggedDisplacement) {
  const auto sets = GeneratedLog(Node(2.0f), {150});
  const KStepOptions options = SmallOptions();
  const auto result = RunKStepEval({StandStill(), Node(2.0f)}, {"still", "exact"}, sets, options);
  const auto draws = DrawKStepRollouts(sets, "sceneA", options, 0);
  ASSERT_EQ(draws.size(), 12u);
  std::vector<std::vector<double>> position(20), heading(20);
  for (std::size_t r = 0; r < 12; ++r) {
    const auto& rollout = result.rollouts[r];
    ASSERT_EQ(rollout.label, "still");
    ASSERT_EQ(rollout.position_error.size(), 20u);
    ASSERT_EQ(rollout.heading_error.size(), 20u);
    const auto logged = LoggedStates(draws[r].window, 20);
    for (std::size_t k = 1; k <= 20; ++k) {
      const double distance = std::hypot(logged[k][kPx] - logged[0][kPx], logged[k][kPy] - logged[0][kPy]);
      const double turn = std::abs(std::remainder(logged[k][kPsi] - logged[0][kPsi], 2.0 * M_PI));
      EXPECT_NEAR(rollout.position_error[k - 1], distance, 1e-9) << "rollout " << r << " step " << k;
      EXPECT_NEAR(rollout.heading_error[k - 1], turn, 1e-9) << "rollout " << r << " step " << k;
      position[k - 1].push_back(distance);
      heading[k - 1].push_back(turn);
    }
  }
  // The bands are the quantiles of those values; the logged robot drives ≈ 1.5-2.5 m/s.
  const auto* still = result.Find("still", "sceneA");
  ASSERT_NE(still, nullptr);
  for (std::size_t k = 0; k < 20; ++k) {
    auto sorted = position[k];
    std::sort(sorted.begin(), sorted.end());
    EXPECT_NEAR(still->position.median[k], 0.5 * (sorted[5] + sorted[6]), 1e-9);
    EXPECT_GE(still->position.p90[k], still->position.median[k]);
    EXPECT_LE(still->position.p10[k], still->position.median[k]);
    auto turns = heading[k];
    std::sort(turns.begin(), turns.end());
    EXPECT_NEAR(still->heading.median[k], 0.5 * (turns[5] + turns[6]), 1e-9);
  }
  EXPECT_GT(still->position.median[9], 0.5);  // 1 s of driving
  // The generating model: zero everywhere.
  const auto* exact = result.Find("exact", "sceneA");
  EXPECT_EQ(exact->position.p90.back(), 0.0);
  EXPECT_EQ(exact->heading.p90.back(), 0.0);

  // The report: markdown and CSV at 1 s and the 2 s horizon.
  const std::string md = FormatKStepMarkdown(result);
  EXPECT_NE(md.find("## sceneA"), std::string::npos) << md;
  EXPECT_NE(md.find("position at 1.0 s (m)"), std::string::npos) << md;
  EXPECT_NE(md.find("heading at 2.0 s (rad)"), std::string::npos) << md;
  EXPECT_NE(md.find(fmt::format("| still | {:.3f} [", still->position.median[9])), std::string::npos) << md;
  const fs::path dir = terrafe::testing::TempRoot() / "kstep_summary_test";
  fs::remove_all(dir);
  WriteKStepSummaryCsv(dir / "summary.csv", result);
  const std::string csv = ReadFile(dir / "summary.csv");
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 1 + 2 * 2);  // header + 2 labels × (1 s, 2 s)
  EXPECT_NE(csv.find(fmt::format("still,sceneA,heldout,10,{:.4f},{:.9g},", 10 * result.nominal_dt,
                                 still->position.median[9])),
            std::string::npos)
      << csv;
  fs::remove_all(dir);
}

TEST(KStepEval, RolloutFitIsScoredOnTheSameWindowsUnderItsOwnLabel) {
  const auto sets = GeneratedLog(Node(2.0f), {200});
  KStepOptions options = SmallOptions();
  options.estimators = {KStepEstimator::kLeastSquares, KStepEstimator::kRolloutFit};
  options.rollout_fit.horizon_steps = 5;
  // Fe(1.0) spans gains 1.0 and 0.3, not the generator's 2.0: the fits differ.
  const auto result = RunKStepEval({Fe(1.0f), Node(1.0f)}, {"FE", "NODE"}, sets, options);
  ASSERT_EQ(result.curves.size(), 3u);  // FE, FE+rollout, NODE (a NODE has no coefficients to fit)
  EXPECT_NE(result.Find("FE", "sceneA"), nullptr);
  ASSERT_NE(result.Find("FE+rollout", "sceneA"), nullptr);
  EXPECT_NE(result.Find("NODE", "sceneA"), nullptr);
  EXPECT_EQ(result.Find("NODE+rollout", "sceneA"), nullptr);
  std::vector<double> ls_starts, fit_starts;
  for (const auto& r : result.rollouts) {
    if (r.label == "FE") ls_starts.push_back(r.start_time);
    if (r.label == "FE+rollout") fit_starts.push_back(r.start_time);
  }
  EXPECT_EQ(ls_starts, fit_starts);  // the same windows
  EXPECT_EQ(result.rollout_fit_updates, 12);
  EXPECT_GT(result.rollout_fit_basis_evaluations, 0);
  // 15 chained examples in pieces of 5: 3 pieces per candidate.
  EXPECT_EQ(result.rollout_fit_rollouts % 3, 0);
  EXPECT_LE(result.rollout_fit_cost_reduction, 1.0);
  EXPECT_NE(result.Find("FE+rollout", "sceneA")->median.back(), result.Find("FE", "sceneA")->median.back());
  EXPECT_NE(FormatKStepMarkdown(result).find("'+rollout' labels"), std::string::npos);
  EXPECT_EQ(ParseKStepEstimator("rollout"), KStepEstimator::kRolloutFit);
  EXPECT_THROW(ParseKStepEstimator("gn"), std::invalid_argument);
}

// Three terrains: the evaluated one (gain 2) and two training ones (gains 1 and 0.6).
std::vector<data::TransitionSet> ThreeTerrains() {
  auto sets = GeneratedLog(Node(2.0f), {200}, "sceneA");
  for (const auto& [gain, scene] : {std::pair{1.0f, "sceneB"}, std::pair{0.6f, "sceneC"}}) {
    for (auto& set : GeneratedLog(Node(gain), {150}, scene)) sets.push_back(std::move(set));
  }
  return sets;
}

TEST(KStepEval, PriorEstimatorsShrinkTowardTheTrainingScenesPriorOnTheSameWindows) {
  const auto sets = ThreeTerrains();
  KStepOptions options = SmallOptions();
  options.estimators = {KStepEstimator::kLeastSquares, KStepEstimator::kMap, KStepEstimator::kPriorRidge};
  options.prior_weights = {0.0, std::numeric_limits<double>::infinity()};
  options.prior_scenes = {"sceneA", "sceneB", "sceneC"};  // sceneA is evaluated: left out of its prior
  const auto result = RunKStepEval({Fe(1.0f), Node(1.0f)}, {"FE", "NODE"}, sets, options);
  for (const char* label : {"FE", "FE+map@0", "FE+map@inf", "FE+prior-ridge@0", "FE+prior-ridge@inf", "NODE"}) {
    EXPECT_NE(result.Find(label, "sceneA"), nullptr) << label;
  }
  EXPECT_EQ(result.curves.size(), 6u);  // a NODE has no coefficients to shrink
  // One prior (model 0, sceneA), fitted on sceneB and sceneC only, exactly FitBayesPrior's.
  ASSERT_EQ(result.priors.size(), 1u);
  EXPECT_EQ(result.priors[0].model, 0);
  EXPECT_EQ(result.priors[0].scenes, (std::vector<std::string>{"sceneB", "sceneC"}));
  const std::vector<data::TransitionSet> training(sets.begin() + 1, sets.end());
  const auto expected = adapt::FitBayesPrior(Fe(1.0f), training, options.ridge_lambda, options.prior_shrink);
  EXPECT_EQ(result.priors[0].prior.mean, expected.mean);
  EXPECT_EQ(result.priors[0].prior.covariance, expected.covariance);
  // w = 0 is the plain ridge fit, rollout for rollout; w = inf is the prior itself for both metrics.
  auto rollouts = [&](const std::string& label) {
    std::vector<const KStepRollout*> out;
    for (const auto& r : result.rollouts) {
      if (r.label == label) out.push_back(&r);
    }
    return out;
  };
  const auto ls = rollouts("FE"), map0 = rollouts("FE+map@0"), ridge0 = rollouts("FE+prior-ridge@0");
  const auto map_inf = rollouts("FE+map@inf"), ridge_inf = rollouts("FE+prior-ridge@inf");
  ASSERT_EQ(ls.size(), 12u);
  ASSERT_EQ(map0.size(), 12u);
  ASSERT_EQ(map_inf.size(), 12u);
  for (std::size_t i = 0; i < ls.size(); ++i) {
    EXPECT_EQ(map0[i]->start_time, ls[i]->start_time);  // the same windows
    EXPECT_EQ(map0[i]->accumulated, ls[i]->accumulated);
    EXPECT_EQ(ridge0[i]->accumulated, ls[i]->accumulated);
    EXPECT_EQ(map_inf[i]->accumulated, ridge_inf[i]->accumulated);
  }
  // The prior's α in every window: exactly the rollout with the prior mean.
  std::vector<LogWindow> windows;
  for (const auto& d : DrawKStepRollouts(sets, "sceneA", options, 0)) windows.push_back(d.window);
  const auto predicted = RolloutOverLog(Fe(1.0f), std::vector<Eigen::VectorXd>(windows.size(), expected.mean), windows,
                                        options.horizon_steps);
  const auto logged = LoggedStates(windows[0], options.horizon_steps);
  EXPECT_EQ(map_inf[0]->accumulated.front(), StateSquaredError(predicted[0][1], logged[1]));
  // The generator (gain 2) is outside the prior's terrains (gains 0.6–1): the prior alone is worse than the fit.
  EXPECT_GT(result.Find("FE+map@inf", "sceneA")->median.back(), result.Find("FE", "sceneA")->median.back());
  EXPECT_NE(FormatKStepMarkdown(result).find("'+map' / '+prior-ridge' labels"), std::string::npos);
  EXPECT_EQ(ParseKStepEstimator("map"), KStepEstimator::kMap);
  EXPECT_EQ(ParseKStepEstimator("prior-ridge"), KStepEstimator::kPriorRidge);
  EXPECT_EQ(ToString(KStepEstimator::kPriorRidge), "prior-ridge");
  // One weight: the plain "+map" label.
  options.prior_weights = {2.0};
  options.estimators = {KStepEstimator::kMap};
  const auto single = RunKStepEval({Fe(1.0f)}, {"FE"}, sets, options);
  ASSERT_EQ(single.curves.size(), 1u);
  EXPECT_EQ(single.curves[0].label, "FE+map");
}

TEST(KStepEval, PriorEstimatorsRefuseBadWeightsAndAPriorFromTheEvaluatedScene) {
  const auto sets = ThreeTerrains();
  KStepOptions bad = SmallOptions();
  bad.estimators = {KStepEstimator::kMap};
  bad.prior_weights = {-1.0};
  bad.prior_shrink = 0.0;
  std::string error;
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("prior_weights = -1"), std::string::npos) << error;
  EXPECT_NE(error.find("prior_shrink"), std::string::npos) << error;
  bad = SmallOptions();
  bad.prior_weights = {1.0, 1.0};
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("must not repeat"), std::string::npos) << error;
  bad.prior_weights = {};
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("prior_weights"), std::string::npos) << error;

  KStepOptions options = SmallOptions();
  options.estimators = {KStepEstimator::kLeastSquares, KStepEstimator::kMap};
  auto message = [&](const KStepOptions& o) {
    try {
      RunKStepEval({Fe(1.0f)}, {"FE"}, sets, o);
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  // No prior scenes named (models given loaded, not as folders with a data.json).
  EXPECT_NE(message(options).find("--prior-scenes"), std::string::npos);
  // Only the evaluated scene: nothing is left to fit the prior on.
  options.prior_scenes = {"sceneA"};
  const std::string only_evaluated = message(options);
  EXPECT_NE(only_evaluated.find("never one of them"), std::string::npos) << only_evaluated;
  EXPECT_NE(only_evaluated.find("'sceneA'"), std::string::npos) << only_evaluated;
  // The ls-only evaluation needs no prior scenes.
  options.prior_scenes.clear();
  options.estimators = {KStepEstimator::kLeastSquares};
  EXPECT_EQ(message(options), "no error");
}

TEST(KStepEval, DivergedRolloutsHaveInfinitePositionAndHeadingErrors) {
  const auto sets = GeneratedLog(Node(2.0f), {100});
  const auto result = RunKStepEval({Node(-60.0f)}, {"unstable"}, sets, SmallOptions());
  for (const auto& r : result.rollouts) {
    ASSERT_GT(r.diverged_at, 0);
    EXPECT_TRUE(std::isinf(r.position_error.back()));
    EXPECT_TRUE(std::isinf(r.heading_error.back()));
  }
  EXPECT_NE(FormatKStepMarkdown(result).find("inf [inf, inf]"), std::string::npos);
}

}  // namespace
}  // namespace terrafe::experiments
