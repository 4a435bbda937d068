// `terrafe reproduce`: the paper's evidence end to end (experiments/reproduce.h).
#include <cstdio>
#include <iostream>
#include <memory>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "executor_options.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/progress.h"
#include "terrafe/experiments/job_graph.h"
#include "terrafe/experiments/reproduce.h"

namespace terrafe::cli {

void RegisterReproduce(CLI::App& app) {
  struct Args {
    std::string preset = "quick";
    std::string out = "out/reproduce";
    std::vector<std::string> data;
    std::vector<std::string> train_scenes;
    std::vector<std::string> kstep_scenes;
    std::vector<std::uint64_t> seeds;
    std::string timelapse_scene;
    std::vector<std::string> heldout;
    std::string initial_scene;
    std::string terrain;
    int steps = 0;
    std::string engine;
    double minutes = 0.0;
    int trials = -1;
    int trials_per_job = -1;
    int rollouts = 0;
    int threads = 0;
    bool quiet = false;
    bool print_config = false;
    std::string config_file;
    ExecutorArgs exec;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = app.add_subcommand(
      "reproduce",
      "Regenerate the paper's evidence end to end: collect the 8 scenes -> train FE and NODE over seeds -> one-step "
      "evaluation -> adaptation curve -> k-step rollouts -> rollout timelapse -> closed-loop trials on ice -> "
      "report.md with every table and figure and the paper's claims against the measured figures. Resumable: a stage "
      "that finished with the same configuration is skipped (stages/<stage>.json); rerun after an interruption.");
  cmd->add_option("--preset", args->preset,
                  "quick: minutes on 2 cores (3 min of driving per scene, 2 seeds, 1500 native-engine steps at train's "
                  "quick batch, 4 closed-loop trials K=256 T=60); paper: the paper's sizes (15 min per scene, 10 "
                  "seeds, train's paper preset = 10k native steps, 1000 rollouts, 20 trials K=1000 T=100) - about a "
                  "day and a half on 2 cores, see README")
      ->check(CLI::IsMember({"quick", "paper"}))
      ->capture_default_str();
  cmd->add_option("--out", args->out, "Output folder (report.md, reproduce_config.json, stages/, one folder per stage)")
      ->capture_default_str();
  cmd->add_option("--data", args->data,
                  "Your own logs (run folders or folders of runs) instead of simulated ones; the closed loop is "
                  "then skipped. Use with --train-scenes and --kstep-scenes");
  cmd->add_option("--train-scenes", args->train_scenes, "Scenes to train on (default: the paper's six)")->delimiter(',');
  cmd->add_option("--kstep-scenes", args->kstep_scenes, "Scenes of the k-step evaluation (default scene5,scene1)")
      ->delimiter(',');
  cmd->add_option("--heldout", args->heldout,
                  "Scenes (any names) the evaluation, the claims and the report treat as held out; none may be a "
                  "training scene. Default: the paper's (scene5 interpolation, scene1 extrapolation). Also the "
                  "default --kstep-scenes and --timelapse-scene")
      ->delimiter(',');
  cmd->add_option("--terrain", args->terrain,
                  "Terrain JSON file (format: sim/terrain.h, example: configs/terrains/): its terrains replace the "
                  "built-in ones of the same name (the closed loop runs on scene1) and new names are collected as "
                  "more scenes (held out unless in --train-scenes). Simulated logs only")
      ->check(CLI::ExistingFile);
  cmd->add_option("--initial-scene", args->initial_scene,
                  "With --data: the terrain of the rows before the first trigger of logs with triggers.csv "
                  "(default: those rows are dropped as unlabelled; data stats says how many seconds)");
  cmd->add_option("--timelapse-scene", args->timelapse_scene, "Scene of the rollout timelapse (default scene1)");
  cmd->add_option("--seeds", args->seeds, "Override the training seeds, e.g. 0,1,2")->delimiter(',');
  cmd->add_option("--steps", args->steps, "Override the training steps")->check(CLI::PositiveNumber);
  cmd->add_option("--engine", args->engine,
                  "Override the training engine (train_engine): libtorch or native (quick and paper train native)")
      ->check(CLI::IsMember({"libtorch", "native"}));
  cmd->add_option("--minutes", args->minutes, "Override the simulated minutes per scene")->check(CLI::PositiveNumber);
  cmd->add_option("--trials", args->trials, "Override the closed-loop trials per model (0: skip)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--trials-per-job", args->trials_per_job,
                  "Closed-loop trials per job: a model's trials run as blocks of this many, one job each (parallel "
                  "with --jobs or on Slurm; 0: one job per model; default: the preset's)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--rollouts", args->rollouts, "Override the k-step rollouts per model")->check(CLI::PositiveNumber);
  cmd->add_option("--threads", args->threads, "Threads (default: all cores)")->check(CLI::PositiveNumber);
  cmd->add_flag("--print-config", args->print_config, "Print the effective configuration as JSON and exit");
  cmd->add_option("--config", args->config_file,
                  "A configuration as JSON (the format of reproduce_config.json / --print-config; every key optional, "
                  "on top of --preset); flags given override it")
      ->check(CLI::ExistingFile);
  AddExecutorOptions(cmd, args->exec);
  AddQuietFlag(cmd, args->quiet, "No progress bars");
  cmd->callback([args] {
    if (!args->exec.job.empty()) {
      experiments::RunReproduceJob(args->out, args->exec.job, args->exec.job_threads);
      return;
    }
    if (!args->terrain.empty() && !args->data.empty()) {
      ThrowUsageError("--terrain makes simulated logs; with --data (your logs) nothing is simulated");
    }
    experiments::ReproduceRequest request;
    request.config = experiments::ReproducePreset(args->preset);
    if (!args->config_file.empty()) {
      nlohmann::json base = request.config;
      const nlohmann::json file = ReadJsonFile(args->config_file);
      if (!file.is_object()) throw InputError(args->config_file, 0, "", "must be a JSON object");
      base.update(file);
      request.config = experiments::ReproduceConfigFromJson(base, args->config_file);
    }
    auto& c = request.config;
    if (!args->train_scenes.empty()) c.train_scenes = args->train_scenes;
    if (!args->kstep_scenes.empty()) c.kstep_scenes = args->kstep_scenes;
    if (!args->heldout.empty()) {
      c.heldout_scenes = args->heldout;
      if (args->kstep_scenes.empty()) c.kstep_scenes = args->heldout;
      if (args->timelapse_scene.empty()) c.timelapse_scene = args->heldout.front();
    }
    c.terrain_file = args->terrain;
    if (!args->initial_scene.empty() && args->data.empty()) {
      ThrowUsageError("--initial-scene labels your logs' first rows; it needs --data");
    }
    c.initial_scene = args->initial_scene;
    if (!args->timelapse_scene.empty()) c.timelapse_scene = args->timelapse_scene;
    if (!args->seeds.empty()) c.seeds = args->seeds;
    if (args->steps > 0) c.train_steps = args->steps;
    if (!args->engine.empty()) c.train_engine = args->engine;
    if (args->minutes > 0) c.minutes_per_scene = args->minutes;
    if (args->trials >= 0) c.nav_trials = args->trials;
    if (args->trials_per_job >= 0) c.nav_trials_per_job = args->trials_per_job;
    if (args->rollouts > 0) c.kstep_rollouts = args->rollouts;
    if (args->threads > 0) c.threads = args->threads;
    request.out = args->out;
    request.data.assign(args->data.begin(), args->data.end());
    request.show_progress = !args->quiet;
    request.command_line = CommandLine();
    std::string error;
    if (!c.IsValid(&error)) ThrowUsageError(error);
    if (args->print_config) {
      std::cout << nlohmann::json(c).dump(2) << "\n";
      return;
    }
    const auto executor = MakeExecutorOptions(args->exec, args->threads, args->quiet);
    const std::filesystem::path binary = ThisBinary();
    if (args->exec.print_graph || args->exec.list_jobs) {
      const auto graph = experiments::ReproduceJobGraph(request, binary);
      args->exec.list_jobs ? PrintJobList(graph, std::cout) : PrintJobGraph(graph, std::cout);
      return;
    }
    const auto outcomes = experiments::RunReproduceGraph(request, binary, executor);
    if (args->exec.dry_run) return;
    std::cout << "\nstages:\n";
    for (const auto& o : outcomes) {
      const bool reused = o.skipped && o.note.rfind("done before", 0) == 0;
      std::cout << "  " << o.name << ": "
                << (reused ? "reused (" + FormatDuration(o.wall_s) + " when it ran)"
                           : o.skipped ? "skipped (" + o.note + ")" : "ran (" + FormatDuration(o.wall_s) + ")")
                << "\n";
    }
    std::cout << "report: " << (request.out / "report.md").string() << "\n";
  });
}

}  // namespace terrafe::cli
