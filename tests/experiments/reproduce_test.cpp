#include "terrafe/experiments/reproduce.h"

#include <filesystem>
#include <fstream>
#include <map>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "../test_support.h"

namespace terrafe::experiments {
namespace {
namespace fs = std::filesystem;
using nlohmann::json;

fs::path FreshDir(const std::string& name) {
  const fs::path dir = testing::TempRoot() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

TEST(ReproduceStages, ConfigHashIsStableAndSeesEveryField) {
  const json a = {{"steps", 300}, {"seeds", {0, 1}}};
  EXPECT_EQ(ConfigHash(a), ConfigHash(json{{"seeds", {0, 1}}, {"steps", 300}}));  // key order is canonical
  EXPECT_EQ(ConfigHash(a).size(), 16u);
  EXPECT_NE(ConfigHash(a), ConfigHash(json{{"steps", 301}, {"seeds", {0, 1}}}));
  EXPECT_NE(ConfigHash(a), ConfigHash(json{{"steps", 300}, {"seeds", {0, 2}}}));
}

TEST(ReproduceStages, FinishedStageWithTheSameConfigIsSkippedWithItsResults) {
  const fs::path root = FreshDir("stage-skip");
  const fs::path out = root / "a" / "result.txt";
  int calls = 0;
  auto body = [&] {
    ++calls;
    WriteFileAtomically(out, "x");
    return json{{"value", 42}};
  };
  bool skipped = true;
  auto rec = RunStage(root, "a", json{{"k", 1}}, root / "a", {out}, body, &skipped);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 1);
  EXPECT_TRUE(rec.finished);
  rec = RunStage(root, "a", json{{"k", 1}}, root / "a", {out}, body, &skipped);
  EXPECT_TRUE(skipped);
  EXPECT_EQ(calls, 1);
  EXPECT_EQ(rec.results.at("value"), 42);
  // A missing output reruns the stage.
  fs::remove(out);
  RunStage(root, "a", json{{"k", 1}}, root / "a", {out}, body, &skipped);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 2);
}

TEST(ReproduceStages, ChangedConfigMovesOldOutputsAsideAndReruns) {
  const fs::path root = FreshDir("stage-change");
  const fs::path dir = root / "train";
  auto body = [&] {
    WriteFileAtomically(dir / "weights.txt", "new");
    return json::object();
  };
  bool skipped = false;
  WriteFileAtomically(dir / "weights.txt", "old");
  const auto first = RunStage(root, "train", json{{"steps", 10}}, dir, {dir / "weights.txt"}, [&] {
    return json::object();
  }, &skipped);
  RunStage(root, "train", json{{"steps", 20}}, dir, {dir / "weights.txt"}, body, &skipped);
  EXPECT_FALSE(skipped);
  const fs::path aside = root / ("train.stale-" + first.hash);
  ASSERT_TRUE(fs::exists(aside / "weights.txt")) << "old outputs must be kept, not deleted";
  EXPECT_EQ(ReadFile(aside / "weights.txt"), "old");
  EXPECT_EQ(ReadFile(dir / "weights.txt"), "new");
}

TEST(ReproduceStages, InterruptedStageIsRerun) {
  const fs::path root = FreshDir("stage-interrupt");
  bool skipped = false;
  EXPECT_THROW(RunStage(root, "s", json{{"k", 1}}, {}, {}, []() -> json { throw Error("interrupted"); }, &skipped),
               Error);
  const auto record = json::parse(ReadFile(root / "stages" / "s.json"));
  EXPECT_FALSE(record.at("finished").get<bool>());
  int calls = 0;
  RunStage(root, "s", json{{"k", 1}}, {}, {}, [&] {
    ++calls;
    return json::object();
  }, &skipped);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 1);
}

TEST(ReproduceStages, CorruptRecordIsAnErrorNamingTheFile) {
  const fs::path root = FreshDir("stage-corrupt");
  WriteFileAtomically(root / "stages" / "s.json", "{ not json");
  try {
    RunStage(root, "s", json::object(), {}, {}, [] { return json::object(); }, nullptr);
    FAIL() << "expected an InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("s.json"), std::string::npos) << e.what();
  }
}

// A finished record vouches for its stage only while its results, inputs and outputs are
// what it recorded: an edit reruns the stage, after moving its old outputs aside.
TEST(ReproduceStages, EditedResultsInputsOrOutputsRerunTheStageAfterMovingItsOutputsAside) {
  const fs::path root = FreshDir("stage-content");
  const fs::path dir = root / "eval";
  const fs::path input = root / "logs" / "scene0" / "odom.csv";
  WriteFileAtomically(input, "t,x\n0,1\n1,2\n");
  int calls = 0;
  auto body = [&] {
    ++calls;
    WriteFileAtomically(dir / "one_step.csv", "mse\n0.5\n");
    return json{{"mse", 0.5}};
  };
  StageContent content;
  content.log_inputs = {root / "logs"};
  bool skipped = false;
  const auto first = RunStage(root, "eval", json{{"k", 1}}, dir, {dir / "one_step.csv"}, body, &skipped, content);
  EXPECT_FALSE(first.results_sha256.empty());
  EXPECT_TRUE(first.inputs.contains("logs/scene0/odom.csv")) << first.inputs.dump();
  EXPECT_TRUE(first.outputs.contains("eval/one_step.csv")) << first.outputs.dump();
  RunStage(root, "eval", json{{"k", 1}}, dir, {dir / "one_step.csv"}, body, &skipped, content);
  EXPECT_TRUE(skipped);
  EXPECT_TRUE(StageFinished(root, "eval", json{{"k", 1}}, {dir / "one_step.csv"}, content));

  // Forged numbers in the record: not reused, rerun, the old outputs kept aside.
  json record = json::parse(ReadFile(root / "stages" / "eval.json"));
  record["results"]["mse"] = 0.001;
  WriteFileAtomically(root / "stages" / "eval.json", record.dump(2));
  EXPECT_FALSE(StageFinished(root, "eval", json{{"k", 1}}, {dir / "one_step.csv"}, content));
  auto rec = RunStage(root, "eval", json{{"k", 1}}, dir, {dir / "one_step.csv"}, body, &skipped, content);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 2);
  EXPECT_EQ(rec.results.at("mse"), 0.5);
  EXPECT_TRUE(fs::exists(root / ("eval.stale-" + first.hash + "-changed") / "one_step.csv"));

  // An output edited, then an input truncated: rerun each time.
  WriteFileAtomically(dir / "one_step.csv", "mse\n0.001\n");
  EXPECT_FALSE(StageFinished(root, "eval", json{{"k", 1}}, {dir / "one_step.csv"}, content));
  RunStage(root, "eval", json{{"k", 1}}, dir, {dir / "one_step.csv"}, body, &skipped, content);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 3);
  EXPECT_EQ(ReadFile(dir / "one_step.csv"), "mse\n0.5\n");
  EXPECT_TRUE(fs::exists(root / ("eval.stale-" + first.hash + "-changed.2") / "one_step.csv"));
  WriteFileAtomically(input, "t,x\n0,1\n");
  EXPECT_FALSE(StageFinished(root, "eval", json{{"k", 1}}, {dir / "one_step.csv"}, content));
  RunStage(root, "eval", json{{"k", 1}}, dir, {dir / "one_step.csv"}, body, &skipped, content);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 4);
  // A file added to the stage's folder is not its output either.
  WriteFileAtomically(dir / "extra.csv", "x\n");
  RunStage(root, "eval", json{{"k", 1}}, dir, {dir / "one_step.csv"}, body, &skipped, content);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 5);
  RunStage(root, "eval", json{{"k", 1}}, dir, {dir / "one_step.csv"}, body, &skipped, content);
  EXPECT_TRUE(skipped);
}

// A record written before records carried content hashes (docs/results/paper/stages) is
// adopted as it is, once, and checked from then on.
TEST(ReproduceStages, RecordWithoutContentHashesIsAdoptedAndCheckedFromThenOn) {
  const fs::path root = FreshDir("stage-legacy");
  const fs::path dir = root / "kstep";
  WriteFileAtomically(dir / "kstep.csv", "k,mse\n1,2\n");
  const json config = {{"k", 1}};
  WriteFileAtomically(root / "stages" / "kstep.json",
                      json{{"stage", "kstep"}, {"config_hash", ConfigHash(config)}, {"finished", true},
                           {"wall_s", 1.0}, {"config", config}, {"results", {{"final", 2.0}}}}
                          .dump(2));
  int calls = 0;
  auto body = [&] {
    ++calls;
    WriteFileAtomically(dir / "kstep.csv", "k,mse\n1,2\n");
    return json{{"final", 2.0}};
  };
  EXPECT_TRUE(StageFinished(root, "kstep", config, {dir / "kstep.csv"}));
  bool skipped = false;
  const auto adopted = RunStage(root, "kstep", config, dir, {dir / "kstep.csv"}, body, &skipped);
  EXPECT_TRUE(skipped);
  EXPECT_EQ(calls, 0);
  EXPECT_EQ(adopted.results.at("final"), 2.0);
  const auto record = ReadStageRecord(root, "kstep");
  ASSERT_TRUE(record.has_value());
  EXPECT_TRUE(record->has_content_hashes());
  EXPECT_TRUE(record->outputs.contains("kstep/kstep.csv"));
  WriteFileAtomically(dir / "kstep.csv", "k,mse\n1,200\n");
  RunStage(root, "kstep", config, dir, {dir / "kstep.csv"}, body, &skipped);
  EXPECT_FALSE(skipped);
  EXPECT_EQ(calls, 1);
}

TEST(ReproducePresets, PaperUsesThePapersSizesAndQuickIsSmall) {
  const auto paper = ReproducePreset("paper");
  EXPECT_EQ(paper.seeds.size(), 10u);
  EXPECT_EQ(paper.train_steps, 10000);
  EXPECT_DOUBLE_EQ(paper.minutes_per_scene, 15.0);
  EXPECT_EQ(paper.kstep_rollouts, 1000);
  EXPECT_EQ(paper.nav_samples, 1000);
  EXPECT_EQ(paper.nav_horizon, 100);
  const auto quick = ReproducePreset("quick");
  EXPECT_LT(quick.train_steps, paper.train_steps);
  EXPECT_EQ(quick.train_steps, 1500);
  EXPECT_EQ(quick.train_engine, "native");
  EXPECT_EQ(quick.seeds, (std::vector<std::uint64_t>{0, 1}));
  EXPECT_DOUBLE_EQ(quick.minutes_per_scene, 3.0);
  std::string error;
  EXPECT_TRUE(quick.IsValid(&error)) << error;
  EXPECT_TRUE(paper.IsValid(&error)) << error;
  EXPECT_THROW(ReproducePreset("fast"), OptionsError);
  auto bad = quick;
  bad.nav_models = {"fe", "magic"};
  EXPECT_FALSE(bad.IsValid(&error));
  EXPECT_NE(error.find("magic"), std::string::npos);
  bad = quick;
  bad.seeds.clear();
  EXPECT_FALSE(bad.IsValid(&error));
}

json EvalResults(double fe_in, double node_in, double fe5, double node5, double fe1, double node1) {
  auto scene = [](const std::string& name, const std::string& role, double fe, double node) {
    return json{{"scene", name}, {"role", role}, {"median", {{"FE", fe}, {"NODE", node}}}};
  };
  return json{{"labels", {"FE", "NODE"}},
              {"scenes",
               {scene("scene0", "in_distribution", fe_in, node_in), scene("scene2", "in_distribution", fe_in, node_in),
                scene("scene5", "interpolation", fe5, node5), scene("scene1", "extrapolation", fe1, node1)}}};
}

TEST(ReproduceClaims, VerdictsFollowTheMeasuredNumbers) {
  const json adapt = {{"first_n_beating_node",
                       {{"scene1", {{"fe-window", 3}, {"fe-window-prior", 1}}},
                        {"scene5", {{"fe-window", 5}, {"fe-window-prior", 2}}}}}};
  const json kstep = {{"final", {{"scene1", {{"FE", 1.0}, {"NODE", 4.0}}}, {"scene5", {{"FE", 2.0}, {"NODE", 3.0}}}}},
                      {"horizon_s", 10.0}};
  const json nav = {{"models",
                     {{"FE", {{"trials", 4}, {"collisions", 0}, {"collision_free", 4}}},
                      {"NODE", {{"trials", 4}, {"collisions", 11}, {"collision_free", 1}}}}}};
  auto claims = EvaluateClaims(EvalResults(1e-4, 2e-4, 1e-4, 5e-4, 2e-4, 2e-3), adapt, kstep, nav);
  ASSERT_EQ(claims.size(), 6u);
  for (const auto& c : claims) EXPECT_EQ(c.verdict, "holds") << c.paper << ": " << c.measured;

  // NODE better in distribution, FE's scene5 degraded, 20 points needed, more k-step error, collisions.
  const json adapt_slow = {{"first_n_beating_node", {{"scene1", {{"fe-window", 20}, {"fe-window-prior", nullptr}}}}}};
  const json kstep_bad = {{"final", {{"scene1", {{"FE", 5.0}, {"NODE", 4.0}}}}}};
  const json nav_bad = {{"models",
                         {{"FE", {{"trials", 4}, {"collisions", 3}, {"collision_free", 2}}},
                          {"NODE", {{"trials", 4}, {"collisions", 2}, {"collision_free", 2}}}}}};
  claims = EvaluateClaims(EvalResults(3e-4, 2e-4, 9e-4, 5e-4, 2e-4, 2e-3), adapt_slow, kstep_bad, nav_bad);
  EXPECT_EQ(claims[0].verdict, "does not hold");
  EXPECT_EQ(claims[1].verdict, "does not hold");
  EXPECT_EQ(claims[2].verdict, "holds");
  EXPECT_EQ(claims[3].verdict, "does not hold");
  EXPECT_NE(claims[3].measured.find("never"), std::string::npos) << claims[3].measured;
  EXPECT_EQ(claims[4].verdict, "does not hold on scene1");
  EXPECT_EQ(claims[5].verdict, "does not hold");

  // k-step: FE wins with random examples but loses on scene5 with the preceding ones.
  json kstep_mixed = kstep;
  kstep_mixed["final_preceding"] = {{"scene1", {{"FE", 1.0}, {"NODE", 4.0}}}, {"scene5", {{"FE", 3.5}, {"NODE", 3.0}}}};
  claims = EvaluateClaims(EvalResults(1e-4, 2e-4, 1e-4, 5e-4, 2e-4, 2e-3), adapt, kstep_mixed, nav);
  EXPECT_EQ(claims[4].verdict, "holds with random examples; not on scene5 with the preceding transitions");

  // Collision-free counts completed trials: an FE that never reached its waypoints (it
  // safe-stopped or was stuck until the time limit) has 0 collisions and proves nothing.
  const json nav_still = {{"models",
                           {{"FE", {{"trials", 4}, {"collisions", 0}, {"collision_free", 0}, {"completed", 0}}},
                            {"NODE", {{"trials", 4}, {"collisions", 11}, {"collision_free", 1}, {"completed", 4}}}}}};
  claims = EvaluateClaims(EvalResults(1e-4, 2e-4, 1e-4, 5e-4, 2e-4, 2e-3), adapt, kstep, nav_still);
  EXPECT_EQ(claims[5].verdict, "does not hold (FE completed 0 of 4 trials)") << claims[5].measured;
  EXPECT_NE(claims[5].measured.find("completed: FE 0, NODE 4"), std::string::npos) << claims[5].measured;

  claims = EvaluateClaims(json(), json(), json(), json());
  for (const auto& c : claims) EXPECT_EQ(c.verdict, "not run");
  EXPECT_NE(FormatClaimsTable(claims).find("| 6 |"), std::string::npos);
}

// The whole pipeline at a toy size: every stage runs, writes its outputs and the report;
// a second run reuses every stage.
TEST(ReproducePipeline, TinyRunWritesTheReportAndResumes) {
  const fs::path out = FreshDir("reproduce-tiny");
  ReproduceRequest request;
  auto& c = request.config;
  c.minutes_per_scene = 1.0;
  c.seeds = {0};
  c.train_steps = 2;
  c.eval_every = 1;
  c.eval_examples = 20;
  c.adapt_windows = {2, 5};
  c.adapt_max_queries = 50;
  c.kstep_horizon_steps = 10;
  c.kstep_rollouts = 4;
  c.nav_trials = 1;
  c.nav_samples = 16;
  c.nav_horizon = 8;
  c.nav_max_time_s = 2.0;
  c.nav_models = {"fe", "unicycle"};
  c.nav_precision = "fp32";
  c.compare_cross_minutes = 1.2;  // long enough to cross onto the ice once (at ~65 s)
  c.threads = 1;
  c.train_engine = "native";  // as the quick preset trains
  request.out = out;
  request.show_progress = false;
  const auto first = RunReproduce(request);
  for (const auto& stage : first) {
    if (stage.name != "claims" && stage.name != "report") {
      EXPECT_FALSE(stage.skipped) << stage.name;
    }
  }
  for (const char* path : {"report.md", "reproduce_config.json", "eval/one_step.csv", "adapt/adapt_curve.csv",
                           "kstep/kstep.csv", "navigate/comparison.md", "compare/compare.md", "compare/compare.csv",
                           "compare/pavement-ice-crossing/odom.csv", "models/fe-seed0/checkpoint/manifest.json",
                           "models/node-seed0/checkpoint/manifest.json", "stages/train.json"}) {
    EXPECT_TRUE(fs::exists(out / path)) << path;
  }
  for (const char* model : {"fe-seed0", "node-seed0"}) {
    const auto options = nlohmann::json::parse(ReadFile(out / "models" / model / "train_config.json"));
    EXPECT_EQ(options.value("engine", "libtorch"), "native") << model;
  }
  EXPECT_EQ(nlohmann::json::parse(ReadFile(out / "reproduce_config.json")).value("train_engine", ""), "native");
  const std::string report = ReadFile(out / "report.md");
  EXPECT_NE(report.find("The paper's claims, measured"), std::string::npos);
  EXPECT_NE(report.find("for 2 steps (trainer preset quick, native engine)"), std::string::npos) << report.substr(0, 800);
  EXPECT_NE(report.find("| scene1 | extrapolation |"), std::string::npos) << report;
  // The compare stage: every method the FE and NODE feed, on the held-out scenes and the crossing.
  const std::string compare_csv = ReadFile(out / "compare" / "compare.csv");
  for (const char* method : {"zero-change", "node", "fe-rls", "fe-bayes", "fe-kalman"}) {
    EXPECT_NE(compare_csv.find(std::string(",") + method + ","), std::string::npos) << method;
  }
  EXPECT_EQ(compare_csv.find("nf-rls"), std::string::npos);  // reproduce trains no Neural-Fly features
  EXPECT_NE(compare_csv.find("pavement-ice-crossing"), std::string::npos) << compare_csv.substr(0, 400);
  EXPECT_NE(report.find("Online adaptation methods, streamed"), std::string::npos);
  EXPECT_NE(report.find("fe-bayes"), std::string::npos);

  const auto second = RunReproduce(request);
  for (const auto& stage : second) {
    if (stage.name != "claims" && stage.name != "report") {
      EXPECT_TRUE(stage.skipped) << stage.name;
    }
  }
  EXPECT_EQ(ReadFile(out / "report.md").find("The paper's claims"), report.find("The paper's claims"));

  // What the records cannot vouch for is run again: forged numbers in stages/eval.json; a
  // truncated log under its intact record (collected again, moved out of logs/, so that the
  // models trained on the log as it was stay valid); and a checkpoint that another engine
  // trained into an interrupted training's folder (moved aside, trained afresh).
  const json eval_record = json::parse(ReadFile(out / "stages" / "eval.json"));
  json forged = eval_record;
  forged["results"]["scenes"][0]["median"]["FE"] = 1e-12;
  WriteFileAtomically(out / "stages" / "eval.json", forged.dump(2));
  const fs::path odom_path = out / "logs" / "scene0" / "odom.csv";
  const std::string odom = ReadFile(odom_path);
  WriteFileAtomically(odom_path, odom.substr(0, odom.find('\n', odom.size() / 2) + 1));  // whole rows: it parses
  json train_record = json::parse(ReadFile(out / "stages" / "train-fe-seed0.json"));
  train_record["finished"] = false;
  WriteFileAtomically(out / "stages" / "train-fe-seed0.json", train_record.dump(2));
  const fs::path manifest_path = out / "models" / "fe-seed0" / "checkpoint" / "manifest.json";
  json manifest = json::parse(ReadFile(manifest_path));
  manifest["resume"]["engines"] = json::array({{{"engine", "libtorch"}, {"from_step", 0}}});
  WriteFileAtomically(manifest_path, manifest.dump(2));
  std::map<std::string, bool> skipped;
  for (const auto& stage : RunReproduce(request)) skipped[stage.name] = stage.skipped;
  EXPECT_FALSE(skipped.at("eval"));
  EXPECT_FALSE(skipped.at("collect-scene0"));
  EXPECT_TRUE(skipped.at("collect-scene1"));
  EXPECT_FALSE(skipped.at("train-fe-seed0"));
  EXPECT_TRUE(skipped.at("train-node-seed0")) << "the log collected again is the one it was trained on";
  EXPECT_EQ(ReadFile(odom_path), odom);
  EXPECT_TRUE(fs::exists(out / "logs.stale" / ("scene0.stale-" + json::parse(ReadFile(out / "stages" / "collect-scene0.json"))
                                                                     .at("config_hash")
                                                                     .get<std::string>() +
                                               "-changed")));
  EXPECT_FALSE(fs::exists(out / "logs" / "scene0.stale")) << "a moved-aside log inside logs/ is read as a run";
  EXPECT_TRUE(fs::exists(out / "models" / "fe-seed0.stale-engine" / "checkpoint" / "manifest.json"));
  EXPECT_EQ(json::parse(ReadFile(manifest_path)).at("resume").at("engines"),
            json::array({{{"engine", "native"}, {"from_step", 0}}}));
  const json rerun_eval = json::parse(ReadFile(out / "stages" / "eval.json"));
  EXPECT_NE(rerun_eval["results"]["scenes"][0]["median"]["FE"].get<double>(), 1e-12);
  EXPECT_EQ(ReadFile(out / "report.md").find("1.00e-12"), std::string::npos);
}

}  // namespace
}  // namespace terrafe::experiments
