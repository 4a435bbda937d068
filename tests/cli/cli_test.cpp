// The terrafe command line as a user meets it (issue 12, D.19-D.22, A.3-A.5): exit status 2
// for usage errors and 1 for runtime errors, options checked before any output, -q
// everywhere, and the options that used to be ignored silently.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "terrafe/core/file_io.h"
#include "terrafe/experiments/subprocess.h"
#include "test_support.h"

namespace terrafe {
namespace {

namespace fs = std::filesystem;
using experiments::ProcessResult;

ProcessResult Terrafe(std::vector<std::string> args) {
  args.insert(args.begin(), TERRAFE_CLI_PATH);
  return experiments::RunProcess(args);
}

fs::path FreshDir(const std::string& name) {
  const fs::path dir = terrafe::testing::TempRoot() / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

const fs::path kTerrains = fs::path(TERRAFE_SOURCE_DIR) / "configs" / "terrains";

TEST(CliExitStatus, UsageErrorsAreTwoAndHelpDocumentsThem) {
  for (const std::vector<std::string>& args :
       std::vector<std::vector<std::string>>{{"--no-such-flag"},
                                             {},
                                             {"train"},  // --data and --out are required
                                             {"train", "--data", "x", "--out", "y", "--preset", "huge"},
                                             {"collect", "--out", "x", "--minutes", "-1"},
                                             {"eval", "--model", "m", "--data", "d", "--examples", "zero"},
                                             // --initial-scene labels the user's logs: it needs --data
                                             {"reproduce", "--initial-scene", "grass", "--out", "x"}}) {
    const auto run = Terrafe(args);
    EXPECT_EQ(run.exit_code, 2) << (args.empty() ? "(no args)" : args[0]) << ": " << run.output;
  }
  const auto help = Terrafe({"--help"});
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.output.find("Exit status: 0 success, 1 runtime error"), std::string::npos) << help.output;
  const auto sub_help = Terrafe({"navigate", "--help"});
  EXPECT_EQ(sub_help.exit_code, 0);
  EXPECT_NE(sub_help.output.find("2 usage error"), std::string::npos);
  EXPECT_EQ(Terrafe({"--version"}).exit_code, 0);
}

TEST(CliExitStatus, RuntimeErrorsAreOne) {
  const fs::path dir = FreshDir("cli-runtime");
  const auto run = Terrafe({"eval", "--model", (dir / "none").string(), "--data", (dir / "none").string()});
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_NE(run.output.find("terrafe: error:"), std::string::npos) << run.output;
}

TEST(CliOptions, EveryCommandTakesQuiet) {
  for (const std::vector<std::string>& cmd : std::vector<std::vector<std::string>>{{"collect"},
                                                                                   {"data", "stats"},
                                                                                   {"train"},
                                                                                   {"eval"},
                                                                                   {"adapt-curve"},
                                                                                   {"adapt-switch"},
                                                                                   {"navigate"},
                                                                                   {"bench", "rollout"},
                                                                                   {"bench", "mppi"},
                                                                                   {"bench", "train"},
                                                                                   {"plot", "training"},
                                                                                   {"plot", "timelapse"},
                                                                                   {"plot", "error-per-scene"},
                                                                                   {"kstep"},
                                                                                   {"reproduce"}}) {
    auto args = cmd;
    args.push_back("-q");
    args.push_back("--help");
    const auto run = Terrafe(args);
    EXPECT_EQ(run.exit_code, 0) << cmd.back() << ": " << run.output;
    EXPECT_NE(run.output.find("--quiet"), std::string::npos) << cmd.back();
  }
}

// `bench train` times both engines; tiny batch: seconds.
TEST(CliBenchTrain, TimesTheNativeEngineAndLibTorchPerModel) {
  const auto run = Terrafe({"bench", "train", "-q", "--functions", "2", "--example-points", "10", "--query-points",
                            "20", "--repetitions", "1", "--threads", "1"});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  for (const char* row : {"fe    native fp32", "fe    libtorch fp32", "node  native fp32", "node  libtorch fp32"}) {
    EXPECT_NE(run.output.find(row), std::string::npos) << row << " missing: " << run.output;
  }
  // The bf16 row, or (on a CPU where oneDNN has only reference bf16 kernels) the message that
  // says why it was skipped.
  for (const std::string model : {"fe", "node"}) {
    const bool row = run.output.find(model + (model == "fe" ? "    " : "  ") + "native bf16") != std::string::npos;
    const bool skipped = run.output.find(model + " native bf16: skipped (") != std::string::npos;
    EXPECT_TRUE(row || skipped) << model << " native bf16 neither timed nor skipped with a reason: " << run.output;
  }
}

// --no-native-fp32 --no-libtorch: the native bf16 rows alone (or the reason they are skipped).
TEST(CliBenchTrain, NoNativeFp32NoLibTorchTimesOnlyTheBf16Engine) {
  const auto run = Terrafe({"bench", "train", "-q", "--functions", "2", "--example-points", "10", "--query-points",
                            "20", "--repetitions", "1", "--threads", "1", "--no-native-fp32", "--no-libtorch"});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_EQ(run.output.find("native fp32"), std::string::npos) << run.output;
  EXPECT_EQ(run.output.find("libtorch"), std::string::npos) << run.output;
  for (const std::string model : {"fe", "node"}) {
    const bool row = run.output.find(model + (model == "fe" ? "    " : "  ") + "native bf16") != std::string::npos;
    const bool skipped = run.output.find(model + " native bf16: skipped (") != std::string::npos;
    EXPECT_TRUE(row || skipped) << model << ": " << run.output;
  }
}

// -q silences every status line, including collect's "up to date, skipped" on a rerun.
TEST(CliOptions, QuietCollectRerunPrintsNothing) {
  const fs::path dir = FreshDir("cli_quiet_collect");
  const std::vector<std::string> args = {"collect",   "-q",   "--scene", "scene3",
                                         "--minutes", "0.05", "--out",   (dir / "c").string()};
  const auto first = Terrafe(args);
  ASSERT_EQ(first.exit_code, 0) << first.output;
  const auto again = Terrafe(args);
  EXPECT_EQ(again.exit_code, 0) << again.output;
  EXPECT_EQ(again.output.find("up to date"), std::string::npos) << again.output;
  auto loud = args;
  loud.erase(loud.begin() + 1);
  EXPECT_NE(Terrafe(loud).output.find("up to date"), std::string::npos);
}

TEST(CliOptions, BadOptionsFailBeforeAnyWorkOrOutput) {
  const fs::path dir = FreshDir("cli-validate");
  auto collect = Terrafe({"collect", "--scene", "scene9", "--out", (dir / "c").string()});
  EXPECT_EQ(collect.exit_code, 2) << collect.output;
  EXPECT_NE(collect.output.find("unknown terrain 'scene9'"), std::string::npos) << collect.output;
  EXPECT_EQ(collect.output.find("collect scene"), std::string::npos) << "a progress bar was drawn: " << collect.output;
  EXPECT_FALSE(fs::exists(dir / "c"));

  auto navigate = Terrafe({"navigate", "--trials", "0", "--out", (dir / "n").string()});
  EXPECT_EQ(navigate.exit_code, 2) << navigate.output;
  EXPECT_EQ(navigate.output.find("navigate:"), std::string::npos) << "a banner was printed: " << navigate.output;
  EXPECT_FALSE(fs::exists(dir / "n"));
}

TEST(CliNavigate, ExplicitPriorLogsMustExist) {
  const fs::path dir = FreshDir("cli-prior");
  const auto run = Terrafe(
      {"navigate", "--model", "unicycle", "--prior-logs", (dir / "missing").string(), "--out", (dir / "n").string()});
  EXPECT_EQ(run.exit_code, 2) << run.output;
  EXPECT_NE(run.output.find("--prior-logs"), std::string::npos) << run.output;
  EXPECT_FALSE(fs::exists(dir / "n"));
}

// The --mppi file's K and T are used unless --samples / --horizon is given.
TEST(CliNavigate, MppiFileKAndTWinUnlessTheFlagsAreGiven) {
  const fs::path dir = FreshDir("cli-mppi");
  WriteFileAtomically(dir / "mppi.json", R"({"num_samples": 16, "horizon": 10})");
  auto config_of = [&](const std::vector<std::string>& extra, const std::string& name) {
    std::vector<std::string> args = {"navigate",
                                     "--model",
                                     "unicycle",
                                     "--trials",
                                     "1",
                                     "--max-time",
                                     "0.5",
                                     "--mppi",
                                     (dir / "mppi.json").string(),
                                     "--out",
                                     (dir / name).string(),
                                     "-q"};
    args.insert(args.end(), extra.begin(), extra.end());
    const auto run = Terrafe(args);
    EXPECT_EQ(run.exit_code, 0) << run.output;
    return nlohmann::json::parse(ReadFile(dir / name / "forest-scene1" / "unicycle" / "config.json"));
  };
  const auto from_file = config_of({}, "file");
  EXPECT_EQ(from_file["mppi"]["num_samples"], 16);
  EXPECT_EQ(from_file["mppi"]["horizon"], 10);
  const auto flags = config_of({"--samples", "24", "--horizon", "12"}, "flags");
  EXPECT_EQ(flags["mppi"]["num_samples"], 24);
  EXPECT_EQ(flags["mppi"]["horizon"], 12);
}

TEST(CliTerrain, CollectAndNavigateTakeATerrainFile) {
  const fs::path dir = FreshDir("cli-terrain");
  const auto collect = Terrafe({"collect", "--terrain", (kTerrains / "gravel.json").string(), "--minutes", "0.05",
                                "--out", (dir / "gravel").string(), "-q"});
  ASSERT_EQ(collect.exit_code, 0) << collect.output;
  const auto config = nlohmann::json::parse(ReadFile(dir / "gravel" / "collect_config.json"));
  EXPECT_EQ(config["scene"], "gravel");
  EXPECT_DOUBLE_EQ(config["terrain_params"]["forward"]["extremum_value"].get<double>(), 0.6);

  const auto several = Terrafe(
      {"navigate", "--terrain", (kTerrains / "mixed_user_terrains.json").string(), "--out", (dir / "n").string()});
  EXPECT_EQ(several.exit_code, 2) << several.output;
  EXPECT_NE(several.output.find("defines 2 terrains"), std::string::npos) << several.output;

  const auto navigate =
      Terrafe({"navigate", "--terrain", (kTerrains / "gravel.json").string(), "--model", "unicycle", "--trials", "1",
               "--max-time", "0.5", "--samples", "16", "--horizon", "8", "--out", (dir / "n").string(), "-q"});
  ASSERT_EQ(navigate.exit_code, 0) << navigate.output;
  const auto nav_config = nlohmann::json::parse(ReadFile(dir / "n" / "forest-gravel" / "unicycle" / "config.json"));
  EXPECT_EQ(nav_config["terrain"], "gravel");
  EXPECT_DOUBLE_EQ(nav_config["terrain_params"]["sideways"]["extremum_value"].get<double>(), 0.55);

  const auto reproduce = Terrafe({"reproduce", "--terrain", (kTerrains / "gravel.json").string(), "--data",
                                  (dir / "gravel").string(), "--out", (dir / "r").string()});
  EXPECT_EQ(reproduce.exit_code, 2) << reproduce.output;
}

// A log without a terrain switch: adapt-switch refuses with the reason before training
// (it used to print recovery 0.00, error nan, and exit 0).
TEST(CliAdaptSwitch, LogWithoutASwitchIsRefusedBeforeTraining) {
  const fs::path dir = FreshDir("cli-adapt-switch");
  ASSERT_EQ(
      Terrafe({"collect", "--scene", "scene0", "--minutes", "0.5", "--out", (dir / "log").string(), "-q"}).exit_code,
      0);
  const auto run = Terrafe(
      {"adapt-switch", "--log", (dir / "log").string(), "--train-until", "100", "--out", (dir / "out").string(), "-q"});
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_NE(run.output.find("not measurable: no terrain switch"), std::string::npos) << run.output;
  EXPECT_FALSE(fs::exists(dir / "out" / "fe-log")) << "trained before refusing";
}

}  // namespace
}  // namespace terrafe

namespace terrafe {
namespace {

TEST(CliCompare, UnknownMethodIsAUsageErrorAndAnEmptyDataFolderARuntimeError) {
  const fs::path dir = FreshDir("cli-compare");
  const auto bad =
      Terrafe({"compare", "--data", dir.string(), "--out", (dir / "out").string(), "--methods", "zero-change,reptile"});
  EXPECT_EQ(bad.exit_code, 2) << bad.output;
  EXPECT_NE(bad.output.find("unknown method 'reptile'"), std::string::npos) << bad.output;
  EXPECT_FALSE(fs::exists(dir / "out"));
  // A method whose models are missing: refused before anything is read or written.
  const auto no_models =
      Terrafe({"compare", "--data", dir.string(), "--out", (dir / "out").string(), "--methods", "fe-rls"});
  EXPECT_EQ(no_models.exit_code, 1) << no_models.output;
  EXPECT_NE(no_models.output.find("method 'fe-rls' needs --fe models"), std::string::npos) << no_models.output;
  EXPECT_FALSE(fs::exists(dir / "out"));
  for (const std::string m : {"alpaca", "maml", "fe-res-rls"}) {
    const auto meta = Terrafe({"compare", "--data", dir.string(), "--out", (dir / "out").string(), "--methods", m});
    EXPECT_EQ(meta.exit_code, 1) << meta.output;
    const std::string needs = m == "fe-res-rls" ? "fe-res" : m;
    EXPECT_NE(meta.output.find("method '" + m + "' needs --" + needs + " models"), std::string::npos) << meta.output;
  }
  // A model folder of another kind given as --alpaca: a clear runtime error.
  fs::create_directories(dir / "fe" / "checkpoint");
  WriteFileAtomically(dir / "fe" / "checkpoint" / "model.json", "{}");
  const auto wrong = Terrafe({"compare", "--data", dir.string(), "--out", (dir / "out").string(), "--alpaca",
                              (dir / "fe").string(), "--methods", "alpaca"});
  EXPECT_EQ(wrong.exit_code, 1) << wrong.output;
  EXPECT_NE(wrong.output.find("not an ALPaCA one"), std::string::npos) << wrong.output;
  // train --model alpaca|maml: flags of the FE/NODE trainer and unknown config keys are usage errors.
  const auto bases =
      Terrafe({"train", "--model", "alpaca", "--data", dir.string(), "--out", (dir / "a").string(), "--bases", "4"});
  EXPECT_EQ(bases.exit_code, 2) << bases.output;
  WriteFileAtomically(dir / "maml.json", R"({"inner_steps": 2, "outer_steps": 5})");
  const auto config = Terrafe({"train", "--model", "maml", "--data", dir.string(), "--out", (dir / "m").string(),
                               "--config", (dir / "maml.json").string()});
  EXPECT_EQ(config.exit_code, 2) << config.output;
  EXPECT_NE(config.output.find("unknown MAML trainer option 'outer_steps'"), std::string::npos) << config.output;
  // train --model fe-res: the native engine is refused by name before anything is read or written.
  const auto native = Terrafe(
      {"train", "--model", "fe-res", "--engine", "native", "--data", dir.string(), "--out", (dir / "r").string()});
  EXPECT_EQ(native.exit_code, 2) << native.output;
  EXPECT_NE(native.output.find("--engine native"), std::string::npos) << native.output;
  EXPECT_FALSE(fs::exists(dir / "r"));
  // A folder without runs.
  const auto empty =
      Terrafe({"compare", "--data", dir.string(), "--out", (dir / "out").string(), "--methods", "zero-change"});
  EXPECT_EQ(empty.exit_code, 1) << empty.output;
  EXPECT_FALSE(fs::exists(dir / "out" / "compare.csv"));
  const auto help = Terrafe({"compare", "--help"});
  EXPECT_EQ(help.exit_code, 0);
  EXPECT_NE(help.output.find("--bayes-forgetting"), std::string::npos);
}

// train --keep-best-on: the model of the lowest evaluation on a validation terrain lands in
// OUT/best/ and the report names it; an unknown set is refused before training, with the names.
TEST(CliTrain, KeepBestOnAValidationTerrainWritesBestAndUnknownSetsAreRefused) {
  const fs::path dir = terrafe::testing::TempRoot() / "terrafe_cli_keep_best";
  fs::remove_all(dir);
  const auto collect = Terrafe({"collect", "-q", "--scene", "scene0", "scene2", "scene3", "--minutes", "0.5", "--out",
                                (dir / "runs").string()});
  ASSERT_EQ(collect.exit_code, 0) << collect.output;
  const std::vector<std::string> base = {"train", "-q", "--model", "fe", "--preset", "smoke", "--data",
                                         (dir / "runs").string(), "--train-scenes", "scene0,scene2", "--steps", "20",
                                         "--threads", "1"};
  auto with = [&](std::vector<std::string> extra) {
    std::vector<std::string> args = base;
    args.insert(args.end(), extra.begin(), extra.end());
    return Terrafe(args);
  };
  const auto unknown = with({"--out", (dir / "bad").string(), "--keep-best-on", "scene7"});
  EXPECT_EQ(unknown.exit_code, 1) << unknown.output;
  EXPECT_NE(unknown.output.find("'scene7' is not an evaluation set"), std::string::npos) << unknown.output;
  EXPECT_NE(unknown.output.find("scene3"), std::string::npos) << unknown.output;
  EXPECT_FALSE(fs::exists(dir / "bad" / "checkpoint"));
  const auto run = with({"--out", (dir / "fe").string(), "--keep-best-on", "scene3"});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("best " + (dir / "fe" / "best").string() + " (step "), std::string::npos) << run.output;
  const auto selection = nlohmann::json::parse(ReadFile(dir / "fe" / "best" / "selection.json"));
  EXPECT_EQ(selection.at("set"), "scene3");
  // best/ is a model folder like any other.
  const auto eval = Terrafe({"eval", "--model", (dir / "fe" / "best").string(), "--data", (dir / "runs").string()});
  EXPECT_EQ(eval.exit_code, 0) << eval.output;
  const auto meta = Terrafe({"train", "--model", "alpaca", "--data", (dir / "runs").string(), "--out",
                             (dir / "a").string(), "--keep-best-on", "scene3"});
  EXPECT_EQ(meta.exit_code, 2) << meta.output;
  fs::remove_all(dir);
}

// compare's default methods are the ones whose models are given (and the model-free ones):
// `--fe A` alone compares what A feeds, where it asked for --node and --nf models before.
TEST(CliCompare, TheDefaultMethodsAreTheOnesWhoseModelsAreGiven) {
  const fs::path dir = FreshDir("cli-compare-default");
  const auto collect = Terrafe({"collect", "-q", "--scene", "scene0", "scene1", "--minutes", "0.5", "--out",
                                (dir / "runs").string()});
  ASSERT_EQ(collect.exit_code, 0) << collect.output;
  const auto train = Terrafe({"train", "-q", "--model", "fe", "--preset", "smoke", "--data", (dir / "runs").string(),
                              "--train-scenes", "scene0", "--steps", "5", "--threads", "1", "--out",
                              (dir / "fe").string()});
  ASSERT_EQ(train.exit_code, 0) << train.output;
  const auto run = Terrafe({"compare", "--fe", (dir / "fe").string(), "--data", (dir / "runs" / "scene1").string(),
                            "--prior-data", (dir / "runs").string(), "--prior-scenes", "scene0", "--horizons", "1",
                            "--out", (dir / "out").string()});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("compare: left out for want of models (--fe, --node, --nf): node, nf-rls"),
            std::string::npos)
      << run.output;
  const std::string csv = ReadFile(dir / "out" / "compare.csv");
  for (const char* method : {"zero-change", "unicycle", "linear-rls", "fe-prior", "fe-rls", "fe-bayes"}) {
    EXPECT_NE(csv.find(std::string(",") + method + ","), std::string::npos) << method;
  }
  EXPECT_EQ(csv.find(",node,"), std::string::npos);
  EXPECT_EQ(csv.find(",nf-rls,"), std::string::npos);
  fs::remove_all(dir);
}

// A sweep end to end through the local executor. Its jobs (and reproduce's) write their
// training's progress into their log files, a line at every 10 % with its ETA, so `tail -f
// jobs/<id>/log.txt` shows where a long job is (it was silent, its stdout came only at the
// end); and the summary job writes sweep.csv (it crashed on a dangling json before).
TEST(CliSweep, RunsEndToEndWithProgressInTheJobLogsAndASummaryCsv) {
  const fs::path dir = FreshDir("cli-sweep-progress");
  const auto collect = Terrafe({"collect", "-q", "--scene", "scene0", "scene2", "--minutes", "0.5", "--out",
                                (dir / "runs").string()});
  ASSERT_EQ(collect.exit_code, 0) << collect.output;
  // CI silences the bars (.ci/run sets TERRAFE_NO_PROGRESS); this test is about them.
  const char* silenced = std::getenv("TERRAFE_NO_PROGRESS");
  const std::string silenced_value = silenced == nullptr ? "" : silenced;
  ::unsetenv("TERRAFE_NO_PROGRESS");
  const fs::path config = dir / "sweep.yaml";
  WriteFileAtomically(config, "data: [" + (dir / "runs").string() +
                                  "]\ntrain_scenes: [scene0]\npreset: smoke\nmodels: [fe]\nseeds: [0]\n"
                                  "grid:\n  steps: [20]\n");
  const auto sweep = Terrafe({"sweep", config.string(), "--out", (dir / "sweep").string(), "--threads", "1"});
  if (silenced != nullptr) ::setenv("TERRAFE_NO_PROGRESS", silenced_value.c_str(), 1);
  ASSERT_EQ(sweep.exit_code, 0) << sweep.output;
  const std::string log = ReadFile(dir / "sweep" / "jobs" / "train-v00-fe-seed0" / "log.txt");
  EXPECT_NE(log.find("train fe [############################] 100% 20/20"), std::string::npos) << log;
  EXPECT_NE(log.find("train fe [##############..............]  50% 10/20"), std::string::npos) << log;
  EXPECT_EQ(log.find('\r'), std::string::npos) << "a log file gets lines, not a redrawn bar";
  // The summary job (it crashed on a dangling json before) tabulates the run.
  const std::string csv = ReadFile(dir / "sweep" / "sweep.csv");
  EXPECT_EQ(csv.substr(0, csv.find('\n')), "variant,overrides,model,seed,steps,final_train_loss,mse_scene0,mse_scene2");
  EXPECT_NE(csv.find("\nv00,\"{\"\"steps\"\":20}\",fe,0,20,"), std::string::npos) << csv;
  // What scripts read: each job, done, and the folder it wrote.
  const auto jobs = Terrafe({"sweep", config.string(), "--out", (dir / "sweep").string(), "--list-jobs"});
  ASSERT_EQ(jobs.exit_code, 0) << jobs.output;
  EXPECT_EQ(jobs.output, "train-v00-fe-seed0\ttrain\tdone\tmodels/v00/fe-seed0\nsummary\tgather\tdone\t-\n");
  fs::remove_all(dir);
}

// kstep's prior-shrunk estimators: named in the help, bad names and weights are usage errors
// (exit 2, before anything is read), a valid one reaches the model loading (exit 1 here).
TEST(CliKStep, PriorEstimatorsAreNamedAndBadWeightsRefused) {
  const fs::path dir = FreshDir("cli-kstep-prior");
  const auto help = Terrafe({"kstep", "--help"});
  EXPECT_EQ(help.exit_code, 0);
  for (const char* text : {"map", "prior-ridge", "--prior-weights", "--prior-scenes", "--prior-shrink"}) {
    EXPECT_NE(help.output.find(text), std::string::npos) << text;
  }
  const std::vector<std::string> base = {"kstep", "--model", (dir / "none").string(), "--data", (dir / "none").string(),
                                         "--out", (dir / "out").string()};
  auto with = [&](std::vector<std::string> extra) {
    auto args = base;
    args.insert(args.end(), extra.begin(), extra.end());
    return Terrafe(args);
  };
  const auto unknown = with({"--estimators", "ls,bayes"});
  EXPECT_EQ(unknown.exit_code, 2) << unknown.output;
  EXPECT_NE(unknown.output.find("--estimators"), std::string::npos) << unknown.output;
  const auto negative = with({"--estimators", "map", "--prior-weights", "1,-2"});
  EXPECT_EQ(negative.exit_code, 2) << negative.output;
  EXPECT_NE(negative.output.find("--prior-weights"), std::string::npos) << negative.output;
  const auto shrink = with({"--estimators", "map", "--prior-shrink", "0"});
  EXPECT_EQ(shrink.exit_code, 2) << shrink.output;
  EXPECT_NE(shrink.output.find("--prior-shrink"), std::string::npos) << shrink.output;
  const auto valid = with({"--estimators", "ls,map,prior-ridge", "--prior-weights", "0,1,inf"});
  EXPECT_EQ(valid.exit_code, 1) << valid.output;  // parsed; the model folder does not exist
  EXPECT_FALSE(fs::exists(dir / "out" / "kstep.md"));
}

// An invalid input file exits 1 whatever its format, and the message names the file: the
// controller YAML (its content used to exit 2), JSON options files (their parser's message
// used to come without the file name) and devices such as /dev/zero (read until memory ran out).
TEST(CliExitStatus, InvalidConfigFilesAreOneAndNameTheFile) {
  const fs::path dir = FreshDir("cli-config-files");
  const fs::path yaml = dir / "bad.yaml";
  WriteFileAtomically(yaml, "controller:\n  batchsize: 64\n");
  const auto navigate = Terrafe({"navigate", "--config", yaml.string(), "--out", (dir / "n").string()});
  EXPECT_EQ(navigate.exit_code, 1) << navigate.output;
  EXPECT_NE(navigate.output.find("terrafe: error: " + yaml.string() + ":2: unknown key 'controller.batchsize'"),
            std::string::npos)
      << navigate.output;
  const auto zero = Terrafe({"navigate", "--config", "/dev/zero", "--out", (dir / "n").string()});
  EXPECT_EQ(zero.exit_code, 1) << zero.output;
  EXPECT_NE(zero.output.find("/dev/zero: not a regular file"), std::string::npos) << zero.output;
  EXPECT_FALSE(fs::exists(dir / "n"));
  const fs::path json = dir / "trainer.json";
  WriteFileAtomically(json, "{\"steps\": 10,}");
  const auto train = Terrafe({"train", "--config", json.string(), "--data", dir.string(), "--out", (dir / "t").string()});
  EXPECT_EQ(train.exit_code, 1) << train.output;
  EXPECT_NE(train.output.find("terrafe: error: " + json.string() + ": not JSON: parse error at line 1"),
            std::string::npos)
      << train.output;
  EXPECT_EQ(train.output.find("[json.exception"), std::string::npos) << train.output;
  WriteFileAtomically(json, "{\"steps\": \"many\"}");
  const auto typed = Terrafe({"train", "--config", json.string(), "--data", dir.string(), "--out", (dir / "t").string()});
  EXPECT_EQ(typed.exit_code, 1) << typed.output;
  EXPECT_NE(typed.output.find(json.string() + ": type must be number"), std::string::npos) << typed.output;
  const auto device = Terrafe({"train", "--config", "/dev/zero", "--data", dir.string(), "--out", (dir / "t").string()});
  EXPECT_EQ(device.exit_code, 1) << device.output;
  EXPECT_NE(device.output.find("/dev/zero: not a regular file"), std::string::npos) << device.output;
  EXPECT_FALSE(fs::exists(dir / "t"));
}

// CLI11's own usage errors carry terrafe's prefix; an empty --out (the current folder) is one.
TEST(CliExitStatus, UsageErrorsArePrefixedAndAnEmptyOutIsOne) {
  const auto flag = Terrafe({"--no-such-flag"});
  EXPECT_EQ(flag.exit_code, 2) << flag.output;
  EXPECT_EQ(flag.output.rfind("terrafe: error: ", 0), 0u) << flag.output;
  for (const std::vector<std::string>& args :
       std::vector<std::vector<std::string>>{{"collect", "--scene", "scene3", "--minutes", "0.01", "--out", ""},
                                             {"navigate", "--out", ""}}) {
    const auto run = Terrafe(args);
    EXPECT_EQ(run.exit_code, 2) << args[0] << ": " << run.output;
    EXPECT_NE(run.output.find("terrafe: error: --out: must not be empty"), std::string::npos) << run.output;
  }
}

}  // namespace
}  // namespace terrafe

// Scene roles, priors and output folders of the evaluation commands, on one tiny model
// trained on scene0 and scene1 (scene1 is the paper's extrapolation scene and scene2 one
// of its training scenes: the roles must come from the model's data.json, not the names).
namespace terrafe {
namespace {

const fs::path& TinyEvalFixture() {
  static const fs::path dir = [] {
    const fs::path d = FreshDir("cli-eval-fixture");
    const auto collect = Terrafe({"collect", "-q", "--scene", "scene0", "scene1", "scene2", "--minutes", "0.5",
                                  "--out", (d / "runs").string()});
    EXPECT_EQ(collect.exit_code, 0) << collect.output;
    const auto train = Terrafe({"train", "-q", "--model", "fe", "--preset", "smoke", "--data", (d / "runs").string(),
                                "--train-scenes", "scene0,scene1", "--steps", "5", "--threads", "1", "--out",
                                (d / "fe").string()});
    EXPECT_EQ(train.exit_code, 0) << train.output;
    return d;
  }();
  return dir;
}

// eval without --out prints the table and writes nothing (it wrote into the model's folder).
TEST(CliEval, WithoutOutWritesNothingIntoTheModelFolder) {
  const fs::path& d = TinyEvalFixture();
  const auto run = Terrafe({"eval", "--model", (d / "fe").string(), "--data", (d / "runs").string(), "--examples", "20"});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("scene2"), std::string::npos) << run.output;
  EXPECT_FALSE(fs::exists(d / "fe" / "eval_one_step.csv"));
  EXPECT_EQ(run.output.find("wrote"), std::string::npos) << run.output;
}

// Two run folders of one name from different paths: refused, not merged into one scene.
TEST(CliEval, TwoRunFoldersOfOneNameAreRefusedNotMerged) {
  const fs::path& d = TinyEvalFixture();
  const fs::path dir = FreshDir("cli-eval-same-name");
  fs::create_directories(dir / "a");
  fs::create_directories(dir / "b");
  fs::copy(d / "runs" / "scene0", dir / "a" / "grass", fs::copy_options::recursive);
  fs::copy(d / "runs" / "scene2", dir / "b" / "grass", fs::copy_options::recursive);
  const auto run = Terrafe({"eval", "--model", (d / "fe").string(), "--data", (dir / "a" / "grass").string(),
                            (dir / "b" / "grass").string(), "--examples", "20", "--out", (dir / "out.csv").string()});
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_NE(run.output.find("would be merged into one scene"), std::string::npos) << run.output;
  EXPECT_FALSE(fs::exists(dir / "out.csv"));
}

// data stats names the subfolders it does not read, nested folders of runs included.
TEST(CliDataStats, NamesTheFoldersItSkips) {
  const fs::path& d = TinyEvalFixture();
  const fs::path dir = FreshDir("cli-data-stats-skips");
  fs::copy(d / "runs" / "scene0", dir / "scene0", fs::copy_options::recursive);
  fs::create_directories(dir / "notes");
  fs::create_directories(dir / "more");
  fs::copy(d / "runs" / "scene2", dir / "more" / "scene2", fs::copy_options::recursive);
  const auto run = Terrafe({"data", "stats", dir.string()});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_NE(run.output.find("skipped " + (dir / "notes").string() + ": not a run (no odom.csv)"), std::string::npos)
      << run.output;
  EXPECT_NE(run.output.find("skipped " + (dir / "more").string() + ": holds runs one level deeper"), std::string::npos)
      << run.output;
}

// A train that fails before writing anything leaves no folder holding only its lock file.
TEST(CliTrain, AFailedTrainLeavesNoLockOnlyFolder) {
  const fs::path& d = TinyEvalFixture();
  const fs::path out = FreshDir("cli-train-fails") / "fe";
  const auto run = Terrafe({"train", "-q", "--model", "fe", "--preset", "smoke", "--data", (d / "runs").string(),
                            "--train-scenes", "scene7", "--steps", "5", "--threads", "1", "--out", out.string()});
  EXPECT_EQ(run.exit_code, 1) << run.output;
  EXPECT_NE(run.output.find("'scene7' is not in the data"), std::string::npos) << run.output;
  EXPECT_FALSE(fs::exists(out)) << "left behind";
}

// kstep and adapt-curve: roles from data.json (scene1 trained on, scene2 not), not the
// paper's names; adapt-curve's prior is the model's stored one.
TEST(CliKStep, RolesComeFromTheModelsTrainingScenes) {
  const fs::path& d = TinyEvalFixture();
  const fs::path out = FreshDir("cli-kstep-roles");
  const auto run = Terrafe({"kstep", "--model", (d / "fe").string(), "--data", (d / "runs").string(), "--scenes",
                            "scene1,scene2", "--horizon-steps", "10", "--rollouts", "3", "--examples", "20", "--out",
                            out.string()});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const std::string md = ReadFile(out / "kstep.md");
  EXPECT_NE(md.find("## scene1 (in_distribution)"), std::string::npos) << md;
  EXPECT_NE(md.find("## scene2 (heldout)"), std::string::npos) << md;
  const std::string csv = ReadFile(out / "kstep.csv");
  EXPECT_NE(csv.find(",scene1,in_distribution,"), std::string::npos);
  EXPECT_NE(csv.find(",scene2,heldout,"), std::string::npos);
}

TEST(CliAdaptCurve, RolesFromDataJsonAndTheStoredPriorOnScenesOfAnyName) {
  const fs::path& d = TinyEvalFixture();
  const fs::path dir = FreshDir("cli-adapt-curve-prior");
  // Scenes that are not the paper's names: the prior must still be the model's (it was all zeros).
  fs::create_directories(dir / "runs");
  fs::copy(d / "runs" / "scene2", dir / "runs" / "grass", fs::copy_options::recursive);
  fs::copy(d / "runs" / "scene1", dir / "runs" / "scene1", fs::copy_options::recursive);
  const auto run = Terrafe({"adapt-curve", "--model", (d / "fe").string(), "--data", (dir / "runs").string(), "--n",
                            "2,5", "--max-queries", "50", "--out", (dir / "out").string()});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const auto config = nlohmann::json::parse(ReadFile(dir / "out" / "config.json"));
  EXPECT_EQ(config.at("prior_source"), "stored");
  EXPECT_EQ(config.at("prior_scenes"), (std::vector<std::string>{"scene0", "scene1"}));
  double norm = 0.0;
  for (double a : config.at("prior").get<std::vector<double>>()) norm += std::abs(a);
  EXPECT_GT(norm, 0.0);
  const std::string csv = ReadFile(dir / "out" / "adapt_curve.csv");
  EXPECT_NE(csv.find("scene1,in_distribution,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("grass,heldout,"), std::string::npos) << csv;
  // A prior fitted on the data is labelled as containing evaluated scenes.
  const auto from_data = Terrafe({"adapt-curve", "--model", (d / "fe").string(), "--data", (dir / "runs").string(),
                                  "--n", "2", "--max-queries", "20", "--prior-scenes", "grass", "--out",
                                  (dir / "out2").string()});
  ASSERT_EQ(from_data.exit_code, 0) << from_data.output;
  EXPECT_NE(from_data.output.find("the prior was fitted on evaluated scenes (grass)"), std::string::npos)
      << from_data.output;
  const auto none = Terrafe({"adapt-curve", "--model", (d / "fe").string(), "--data", (dir / "runs").string(), "--n",
                             "2", "--prior-scenes", "scene7", "--out", (dir / "out3").string()});
  EXPECT_EQ(none.exit_code, 1) << none.output;
  EXPECT_NE(none.output.find("none of the prior scenes (scene7) is in the data"), std::string::npos) << none.output;
}

// compare: without --prior-data the prior is the model's own (its data.json's training
// scenes); --prior-data defaults to those scenes; a held-out evaluated scene in the prior
// is refused; fe-rollout is not a default; fixed methods "do not adapt".
TEST(CliCompare, ThePriorIsTheModelsOwnAndNeverHoldsTheTestTerrain) {
  const fs::path& d = TinyEvalFixture();
  const fs::path dir = FreshDir("cli-compare-prior");
  const std::vector<std::string> base = {"compare", "--fe", (d / "fe").string(), "--data",
                                         (d / "runs" / "scene2").string(), "--horizons", "1"};
  auto with = [&](std::vector<std::string> extra) {
    auto args = base;
    args.insert(args.end(), extra.begin(), extra.end());
    return Terrafe(args);
  };
  const auto own = with({"--out", (dir / "own").string()});
  ASSERT_EQ(own.exit_code, 0) << own.output;
  auto config = nlohmann::json::parse(ReadFile(dir / "own" / "config.json"));
  ASSERT_EQ(config.at("prior_sources").size(), 1u);
  EXPECT_NE(config.at("prior_sources")[0].get<std::string>().find("training split (scene0, scene1;"),
            std::string::npos)
      << config.dump(2);
  EXPECT_TRUE(config.at("prior_includes_evaluated_scenes").empty());
  const auto methods = config.at("options").at("methods").get<std::vector<std::string>>();
  EXPECT_EQ(std::count(methods.begin(), methods.end(), "fe-rollout"), 0);
  EXPECT_EQ(std::count(methods.begin(), methods.end(), "fe-bayes"), 1);
  // --prior-data with every scene: only the training scenes are taken.
  const auto data = with({"--prior-data", (d / "runs").string(), "--out", (dir / "data").string()});
  ASSERT_EQ(data.exit_code, 0) << data.output;
  config = nlohmann::json::parse(ReadFile(dir / "data" / "config.json"));
  EXPECT_NE(config.at("prior_sources")[0].get<std::string>().find("scenes scene0, scene1 (the models' training"),
            std::string::npos)
      << config.dump(2);
  // The test terrain asked for by name: refused before anything is written.
  const auto leak = with({"--prior-data", (d / "runs").string(), "--prior-scenes", "scene0,scene2", "--out",
                          (dir / "leak").string()});
  EXPECT_EQ(leak.exit_code, 1) << leak.output;
  EXPECT_NE(leak.output.find("the prior would contain the test terrain"), std::string::npos) << leak.output;
  EXPECT_FALSE(fs::exists(dir / "leak" / "compare.csv"));
}

// adapt-switch takes --initial-scene and --settle: a mission whose first trigger comes
// late (its first 20 s unlabelled) is measurable with them.
TEST(CliAdaptSwitch, InitialSceneAndSettleMakeALateFirstTriggerMeasurable) {
  const fs::path dir = FreshDir("cli-adapt-switch-late");
  ASSERT_EQ(Terrafe({"collect", "--scene", "scene0", "--minutes", "1", "--out", (dir / "log").string(), "-q"}).exit_code,
            0);
  const std::string odom = ReadFile(dir / "log" / "odom.csv");
  const std::size_t first_row = odom.find('\n') + 1;
  const double t0 = std::stod(odom.substr(first_row, odom.find(',', first_row) - first_row));
  WriteFileAtomically(dir / "log" / "triggers.csv", "Time,Scene\n" + std::to_string(t0 + 20.0) + ",scene1\n" +
                                                        std::to_string(t0 + 35.0) + ",scene0\n");
  const std::vector<std::string> base = {"adapt-switch", "--log", (dir / "log").string(), "--train-until",
                                         std::to_string(t0 + 20.0), "--steps", "5", "--threads", "1", "-q"};
  auto with = [&](std::vector<std::string> extra) {
    auto args = base;
    args.insert(args.end(), extra.begin(), extra.end());
    return Terrafe(args);
  };
  const auto without = with({"--out", (dir / "without").string()});
  EXPECT_EQ(without.exit_code, 1) << without.output;
  EXPECT_NE(without.output.find("not measurable"), std::string::npos) << without.output;
  const auto run = with({"--initial-scene", "scene0", "--settle", "4", "--out", (dir / "out").string()});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  const auto config = nlohmann::json::parse(ReadFile(dir / "out" / "config.json"));
  EXPECT_EQ(config.at("settle_s"), 4.0);
  EXPECT_EQ(config.at("loading").at("initial_scene"), "scene0");
  EXPECT_TRUE(fs::exists(dir / "out" / "switches.csv"));
}

// Values of the Slurm configuration become lines of a bash script: a newline in one of
// them used to put a shell command into the printed (and submitted) script.
TEST(CliSlurm, HostileConfigValuesAreRefusedNamingFileLineAndKey) {
  const fs::path dir = FreshDir("cli-slurm-hostile");
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"partition: \"p1\\ntouch PWNED\"\n", "field 'partition'"},
      {"account: \"lab; touch PWNED\"\n", "field 'account'"},
      {"qos: \"$(touch PWNED)\"\n", "field 'qos'"},
      {"extra: [\"--constraint=avx512\", \"--x\\ntouch PWNED\"]\n", "field 'extra'"},
      {"kinds:\n  train: {time: \"01:00:00\\ntouch PWNED\"}\n", "field 'kinds.train.time'"},
      {"kinds:\n  train: {mem: \"8G `touch PWNED`\"}\n", "field 'kinds.train.mem'"},
  };
  for (const auto& [yaml, field] : cases) {
    WriteFileAtomically(dir / "s.yaml", yaml);
    const auto run = Terrafe({"reproduce", "--executor", "slurm", "--dry-run", "--slurm-config",
                              (dir / "s.yaml").string(), "--out", (dir / "X").string()});
    EXPECT_EQ(run.exit_code, 1) << yaml << run.output;
    EXPECT_NE(run.output.find((dir / "s.yaml").string() + ":"), std::string::npos) << run.output;
    EXPECT_NE(run.output.find(field), std::string::npos) << run.output;
    EXPECT_EQ(run.output.find("#SBATCH"), std::string::npos) << run.output;
    EXPECT_FALSE(fs::exists(dir / "X" / "jobs")) << yaml;
  }
  // The same values given as flags are usage errors.
  for (const auto& [flag, value] :
       std::vector<std::pair<std::string, std::string>>{{"--partition", "p1\ntouch PWNED"},
                                                        {"--account", "a;b"},
                                                        {"--qos", "q q"},
                                                        {"--sbatch-option", "--x\ntouch PWNED"},
                                                        {"--sbatch-option", "--wrap=touch"}}) {
    const auto run =
        Terrafe({"reproduce", "--executor", "slurm", "--dry-run", flag + "=" + value, "--out", (dir / "X").string()});
    EXPECT_EQ(run.exit_code, 2) << flag << " " << value << run.output;
    EXPECT_NE(run.output.find(flag + ":"), std::string::npos) << run.output;
    EXPECT_EQ(run.output.find("#SBATCH"), std::string::npos) << run.output;
  }
  // A value that is fine still reaches the script.
  WriteFileAtomically(dir / "s.yaml", "partition: p1,p2\nextra: [\"--constraint=avx512&ib\"]\n");
  const auto ok = Terrafe({"reproduce", "--executor", "slurm", "--dry-run", "--slurm-config", (dir / "s.yaml").string(),
                           "--out", (dir / "X").string()});
  EXPECT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(ok.output.find("#SBATCH --partition=p1,p2\n"), std::string::npos) << ok.output;
  EXPECT_NE(ok.output.find("#SBATCH --constraint=avx512&ib\n"), std::string::npos) << ok.output;
}

// Terrain names become folder names: one that climbs out of --out is refused before
// anything is written (it used to write <out>/../../../escaped).
TEST(CliTerrain, ANameThatLeavesTheOutputFolderIsRefused) {
  const fs::path dir = FreshDir("cli-terrain-escape");
  const fs::path out = dir / "a" / "b" / "c";
  fs::create_directories(out);
  WriteFileAtomically(dir / "f.json", R"({"/../../../escaped": {"iciness": 0.5}})");
  const auto navigate = Terrafe({"navigate", "--terrain", (dir / "f.json").string(), "--model", "unicycle", "--trials",
                                 "1", "--max-time", "0.5", "--out", (out / "ter").string(), "-q"});
  EXPECT_EQ(navigate.exit_code, 1) << navigate.output;
  EXPECT_NE(navigate.output.find("not a terrain name"), std::string::npos) << navigate.output;
  const auto collect = Terrafe(
      {"collect", "--terrain", (dir / "f.json").string(), "--minutes", "0.05", "--out", (out / "col").string(), "-q"});
  EXPECT_EQ(collect.exit_code, 1) << collect.output;
  EXPECT_NE(collect.output.find("not a terrain name"), std::string::npos) << collect.output;
  for (const auto& entry : fs::recursive_directory_iterator(dir)) {
    EXPECT_EQ(entry.path().filename().string().find("escaped"), std::string::npos) << entry.path();
  }
  EXPECT_FALSE(fs::exists(out / "ter")) << "navigate wrote before refusing";
  // A --label is a folder under --out too.
  const auto label = Terrafe({"navigate", "--model", "unicycle", "--label", "../../../escaped-label", "--trials", "1",
                              "--max-time", "0.5", "--out", (out / "ter").string(), "-q"});
  EXPECT_EQ(label.exit_code, 1) << label.output;
  EXPECT_NE(label.output.find("leaves the output folder"), std::string::npos) << label.output;
  EXPECT_FALSE(fs::exists(dir / "a" / "escaped-label"));
  EXPECT_FALSE(fs::exists(out / "ter" / "forest-scene1" / "comparison.md"));
}

}  // namespace
}  // namespace terrafe
