// `terrafe reproduce`: the paper's evidence end to end (experiments/reproduce.h).
#include <cstdio>
#include <iostream>
#include <memory>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "commands.h"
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
    double minutes = 0.0;
    int trials = -1;
    int rollouts = 0;
    int threads = 0;
    bool quiet = false;
    bool print_config = false;
    std::string config_file;
    // executors
    std::string executor = "local";
    int jobs = 1;
    std::string slurm_config;
    std::string partition, account, qos;
    std::vector<std::string> sbatch_options;
    int max_retries = -1;
    double poll_s = 0.0;
    bool dry_run = false;
    bool print_graph = false;
    // one job (what the executors run)
    std::string job;
    int job_threads = 0;
  };
  auto args = std::make_shared<Args>();
  auto* cmd = app.add_subcommand(
      "reproduce",
      "Regenerate the paper's evidence end to end: collect the 8 scenes -> train FE and NODE over seeds -> one-step "
      "evaluation -> adaptation curve -> k-step rollouts -> rollout timelapse -> closed-loop trials on ice -> "
      "report.md with every table and figure and the paper's claims against the measured figures. Resumable: a stage "
      "that finished with the same configuration is skipped (stages/<stage>.json); rerun after an interruption.");
  cmd->add_option("--preset", args->preset,
                  "quick: minutes on 2 cores (3 min of driving per scene, 2 seeds, train's quick preset = 300 steps, "
                  "4 closed-loop trials K=256 T=60); paper: the paper's sizes (15 min per scene, 10 seeds, train's "
                  "paper preset = 10k steps, 1000 rollouts, 20 trials K=1000 T=100) - days on 2 cores, see README")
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
  cmd->add_option("--minutes", args->minutes, "Override the simulated minutes per scene")->check(CLI::PositiveNumber);
  cmd->add_option("--trials", args->trials, "Override the closed-loop trials per model (0: skip)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--rollouts", args->rollouts, "Override the k-step rollouts per model")->check(CLI::PositiveNumber);
  cmd->add_option("--threads", args->threads, "Threads (default: all cores)")->check(CLI::PositiveNumber);
  cmd->add_flag("--print-config", args->print_config, "Print the effective configuration as JSON and exit");
  cmd->add_option("--config", args->config_file,
                  "A configuration as JSON (the format of reproduce_config.json / --print-config; every key optional, "
                  "on top of --preset); flags given override it")
      ->check(CLI::ExistingFile);
  cmd->add_option("--executor", args->executor,
                  "How the jobs run (collect per scene, train per model x seed, eval, adapt, kstep, timelapse, "
                  "navigate per model, report; see --print-graph): local = --jobs processes on this machine; slurm = "
                  "sbatch job arrays with dependencies (docs/slurm.md)")
      ->check(CLI::IsMember({"local", "slurm"}))
      ->capture_default_str();
  cmd->add_option("--jobs,-j", args->jobs,
                  "local: jobs at once; each gets cores/jobs threads (or --threads, whichever is smaller)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--slurm-config", args->slurm_config,
                  "slurm: resources per job kind (cpus, mem, time) and partition/account/qos/extra sbatch options, "
                  "YAML (example: configs/slurm.yaml); default: built-in resources")
      ->check(CLI::ExistingFile);
  cmd->add_option("--partition", args->partition, "slurm: sbatch --partition (overrides the config file)");
  cmd->add_option("--account", args->account, "slurm: sbatch --account (overrides the config file)");
  cmd->add_option("--qos", args->qos, "slurm: sbatch --qos (overrides the config file)");
  cmd->add_option("--sbatch-option", args->sbatch_options,
                  "slurm: one more sbatch option for every job, as it is, e.g. --sbatch-option=--constraint=avx512 "
                  "(repeatable)");
  cmd->add_option("--max-retries", args->max_retries, "slurm: resubmissions of a failed job (default 2)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_option("--poll", args->poll_s, "slurm: seconds between two squeue polls (default 5)")
      ->check(CLI::PositiveNumber);
  cmd->add_flag("--dry-run", args->dry_run, "slurm: print the sbatch scripts it would submit and exit");
  cmd->add_flag("--print-graph", args->print_graph,
                "Print the job graph (jobs per kind, each job and what it needs, done or not) and exit");
  cmd->add_option("--job", args->job, "Run one job of the graph in --out (what the executors invoke)")->group("");
  cmd->add_option("--job-threads", args->job_threads, "Threads of that job")->group("");
  AddQuietFlag(cmd, args->quiet, "No progress bars");
  cmd->callback([args] {
    if (!args->job.empty()) {
      experiments::RunReproduceJob(args->out, args->job, args->job_threads);
      return;
    }
    if (!args->terrain.empty() && !args->data.empty()) {
      ThrowUsageError("--terrain makes simulated logs; with --data (your logs) nothing is simulated");
    }
    experiments::ReproduceRequest request;
    request.config = experiments::ReproducePreset(args->preset);
    if (!args->config_file.empty()) {
      nlohmann::json base = request.config;
      const nlohmann::json file = [&] {
        try {
          return nlohmann::json::parse(ReadFile(args->config_file));
        } catch (const nlohmann::json::exception& e) {
          throw InputError(args->config_file, 0, "", std::string("not JSON: ") + e.what());
        }
      }();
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
    if (args->minutes > 0) c.minutes_per_scene = args->minutes;
    if (args->trials >= 0) c.nav_trials = args->trials;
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
    experiments::ExecutorOptions executor;
    executor.executor = args->executor;
    executor.jobs = args->jobs;
    executor.threads = args->threads;
    executor.dry_run = args->dry_run;
    executor.show_progress = !args->quiet;
    if (args->dry_run && args->executor != "slurm") ThrowUsageError("--dry-run prints sbatch scripts: it needs --executor slurm");
    if (args->executor == "slurm") {
      executor.slurm = experiments::LoadSlurmOptions(args->slurm_config);
      if (!args->partition.empty()) executor.slurm.partition = args->partition;
      if (!args->account.empty()) executor.slurm.account = args->account;
      if (!args->qos.empty()) executor.slurm.qos = args->qos;
      for (const auto& o : args->sbatch_options) executor.slurm.extra.push_back(o);
      if (args->max_retries >= 0) executor.slurm.max_retries = args->max_retries;
      if (args->poll_s > 0) executor.slurm.poll_s = args->poll_s;
    }
    const std::filesystem::path binary = std::filesystem::read_symlink("/proc/self/exe");
    if (args->print_graph) {
      const auto graph = experiments::ReproduceJobGraph(request, binary);
      std::cout << "jobs per kind:";
      for (const auto& [kind, count] : graph.CountByKind()) std::cout << " " << kind << " " << count;
      std::cout << " (" << graph.jobs.size() << " in all)\n";
      for (const auto& job : graph.jobs) {
        std::cout << "  " << job.id << " [" << job.kind << "]" << (job.done ? " done" : "");
        if (!job.needs.empty()) std::cout << " <- " << fmt::format("{}", fmt::join(job.needs, " "));
        std::cout << "\n";
      }
      return;
    }
    const auto outcomes = experiments::RunReproduceGraph(request, binary, executor);
    if (args->dry_run) return;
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
