#pragma once
// `terrafe reproduce`: the paper's evidence regenerated end to end, as resumable stages
//   collect   simulated logs of the 8 paper scenes (skipped when the user gives --data)
//   train     FE and NODE, one run per seed (each run resumes its own checkpoint)
//   eval      one-step MSE per scene, training curves, error-per-scene figure
//   adapt     one-step MSE against the number of online points
//   kstep     accumulated k-step MSE over the horizon (default 10 s) on scene5 and scene1
//   timelapse predicted rollouts during a fast turn on ice
//   navigate  closed-loop MPPI in seeded forests on ice: FE vs NODE vs unicycle vs oracle
//             (simulator only: skipped for the user's own logs)
//   report    report.md: every table and figure, and the paper's claims against ours
// Every stage records its configuration and a hash of it (with the hashes of the stages
// it depends on) in <out>/stages/<stage>.json. A rerun skips a stage that finished with
// the same hash; a stage whose configuration changed is rerun after its old outputs are
// moved aside to <folder>.stale-<old hash> (nothing is deleted). An interrupted stage
// (no "finished" record) is rerun; training resumes from its checkpoints. A finished record
// also carries content hashes of what the stage read and wrote and of its results (RunStage):
// a stage whose record no longer matches what is there (forged results, a truncated log, an
// edited output) is rerun after its outputs are moved aside, and stderr says why. A training
// folder holding a checkpoint another engine trained is moved aside and trained afresh.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace terrafe::experiments {

struct ReproduceConfig {
  std::string preset = "quick";
  // collect
  double minutes_per_scene = 3.0;
  std::uint64_t collect_seed = 0;
  // train: every model kind × every seed
  std::vector<std::uint64_t> seeds = {0, 1};
  std::string trainer_preset = "quick";  // PresetTrainerOptions (ReproducePreset: the same name)
  // The quick preset trains the quick trainer batch for more steps than `train --preset quick`
  // (300), through the native engine (ReproducePreset); the paper preset uses its trainer
  // preset's steps and engine.
  int train_steps = 1500;                // the trainer preset's steps unless overridden (--steps)
  int eval_every = 100;                  // steps between the training curves' points
  // "" (the trainer preset's engine: quick's is LibTorch, paper's native) | "libtorch" | "native".
  // ReproducePreset("quick") sets "native". Written to JSON only when set, so the paper preset's
  // reproduce_config.json and stage hashes, and older configurations read back, stay as they were.
  std::string train_engine;
  std::vector<std::string> train_scenes; // empty: the paper's
  // Scenes the evaluation, the claims and the report treat as held out (any names; none
  // may be trained on). Empty: the paper's roles (scene5 interpolation, scene1 extrapolation).
  std::vector<std::string> heldout_scenes;
  // Terrain JSON (sim/terrain.h) for the simulated logs and the closed loop: its terrains
  // replace the built-in ones of the same name and any new name is collected as one more
  // scene. Empty: the built-in terrains.
  std::string terrain_file;
  // Your logs (--data): the terrain of rows before the first trigger (empty: dropped).
  std::string initial_scene;
  // eval
  int eval_examples = 100;
  // adapt
  std::vector<int> adapt_windows = {1, 2, 3, 5, 10, 20, 50, 100};
  int adapt_max_queries = 1000;
  // kstep
  std::vector<std::string> kstep_scenes = {"scene5", "scene1"};
  int kstep_horizon_steps = 100;
  int kstep_rollouts = 100;  // per model (seed)
  // compare: the online-adaptation methods streamed over the k-step scenes (held out) and,
  // on the simulator, a pavement -> ice crossing of this many minutes (0: none)
  std::vector<std::string> compare_methods;  // empty: every method the FE and NODE models feed
  double compare_cross_minutes = 2.0;
  // timelapse
  std::string timelapse_scene = "scene1";
  // navigate
  int nav_trials = 4;
  std::uint64_t nav_seed = 100;
  // Trials per closed-loop job: each model's trials run as blocks of this many, one job each
  // (parallel on a cluster). 0: all of a model's trials in one job.
  int nav_trials_per_job = 0;
  int nav_samples = 256;   // navigate's defaults (DefaultNavigationMppi)
  int nav_horizon = 60;
  int nav_oracle_samples = 64;
  double nav_max_time_s = 80.0;  // per trial
  std::vector<std::string> nav_models = {"fe", "node", "unicycle", "oracle"};
  std::string nav_precision = "bf16";  // learned models' rollout engine (fp32 on CPUs without bf16 instructions)
  int threads = 0;                     // 0: all cores

  bool IsValid(std::string* error) const;
};

// "quick" (minutes on 2 cores: 3 min of driving per scene, 2 seeds, 1500 native training steps
// at the quick trainer batch, 8 x (100 + 200) points) or "paper" (the paper's sizes: 15 min of
// driving per scene, 10 seeds, 10k training steps, 1000 rollouts, K = 1000 and T = 100 in
// closed loop).
ReproduceConfig ReproducePreset(const std::string& name);
void to_json(nlohmann::json& j, const ReproduceConfig& config);
// The inverse (reproduce_config.json, reproduce --config): every key optional, unknown keys
// and wrong types are InputError naming `source` and the key; the result is validated.
ReproduceConfig ReproduceConfigFromJson(const nlohmann::json& j, const std::string& source);

struct ReproduceRequest {
  ReproduceConfig config;
  std::filesystem::path out = "out/reproduce";
  // The user's own logs (run folders or folders of runs) instead of simulated ones. Their
  // scenes are the folder names or trigger labels; train_scenes must name some of them.
  std::vector<std::filesystem::path> data;
  bool show_progress = true;
  std::string command_line;  // recorded verbatim in report.md (empty: a command is reconstructed)
};

struct StageOutcome {
  std::string name;
  bool skipped = false;   // finished before with the same configuration
  std::string note;       // why skipped / not applicable
  double wall_s = 0.0;
};

// Runs the jobs of the graph (below) in order, in this process; returns what each did.
// Throws (after recording the jobs that finished) when a job fails; rerunning resumes.
std::vector<StageOutcome> RunReproduce(const ReproduceRequest& request);

// The stages as a graph of jobs (experiments/job_graph.h), each run by one invocation
//   terrafe reproduce --out OUT --job ID --job-threads N
//   collect-<scene>            one per scene (simulated logs only)        kind collect
//   collect                    the scenes' records gathered               kind gather
//   train-<fe|node>-seed<s>    one per model × seed                       kind train
//   train                      the runs' records gathered                 kind gather
//   eval, adapt, kstep, compare, timelapse                                kind = id
//   navigate-<FE|NODE|unicycle|oracle>  one per closed-loop model         kind navigate
//     (with nav_trials_per_job > 0: navigate-<model>-trials<first>-<last>, one per block)
//   navigate                   the comparison of the models' records      kind gather
//   report                     claims + report.md from the records        kind report (always rerun)
// Each job's record is <out>/stages/<id>.json with its configuration hash (the scheme of
// RunStage; the gathering stages keep the hashes of the single-process pipeline), so the
// executors and RunReproduce write the same files and a rerun skips what finished.
// `done` of each job is read from its record. argv[0] of every job: terrafe_binary.
struct JobGraph;
struct ExecutorOptions;
struct ExecutorReport;
JobGraph ReproduceJobGraph(const ReproduceRequest& request, const std::filesystem::path& terrafe_binary);
// Writes <out>/reproduce_config.json and <out>/jobs/request.json (what a job reads), holds
// <out>'s lock and runs the graph with the executor (nothing is written on a dry run).
std::vector<StageOutcome> RunReproduceGraph(const ReproduceRequest& request, const std::filesystem::path& terrafe_binary,
                                            const ExecutorOptions& executor, ExecutorReport* report = nullptr);
// One job of the graph written by RunReproduceGraph into `out` (`terrafe reproduce --job`):
// takes the lock of <out>/jobs/<id>/ (never <out>'s: its driver holds that), writes
// <out>/jobs/<id>/token (host, pid, Slurm job), runs the job, then writes .../finished.
// threads: the job's thread count (0: the configuration's).
void RunReproduceJob(const std::filesystem::path& out, const std::string& id, int threads);

// ---- stage bookkeeping (public for tests) ----

// FNV-1a of the configuration's canonical JSON text, 16 hex digits.
std::string ConfigHash(const nlohmann::json& config);

struct StageRecord {
  std::string name;
  std::string hash;
  bool finished = false;
  double wall_s = 0.0;
  nlohmann::json config;
  nlohmann::json results;  // what the report needs from the stage
  // Content hashes (SHA-256, hex) written with a finished record: of the files the stage
  // read (`inputs`) and wrote (`outputs`), by path (relative to the output folder; absolute
  // outside it; "record:<id>" for the results of another stage's record it read), and of
  // its own `results` (results_sha256). Empty in records written before they existed.
  nlohmann::json inputs = nlohmann::json::object();
  nlohmann::json outputs = nlohmann::json::object();
  std::string results_sha256;
  bool has_content_hashes() const { return !results_sha256.empty(); }
};

// What a stage reads and writes besides its configuration: hashed into its record when it
// finishes and checked before the record is reused.
struct StageContent {
  std::vector<std::filesystem::path> inputs;      // files or folders it reads (a folder: every file under it)
  std::vector<std::filesystem::path> log_inputs;  // log folders it reads (run folders or folders of runs:
                                                  // their odom.csv, cmd_vel.csv and triggers.csv)
  std::vector<std::string> input_records;         // ids of the stages whose recorded results it reads
  // Files or folders it writes. Empty: stage_dir, or (without one) the outputs that must exist.
  std::vector<std::filesystem::path> outputs;
  // Without a stage_dir: a folder of its own moved aside, to <aside_prefix><hash>-changed,
  // when its outputs changed (collect moves logs/<scene> out of logs/, where it would be
  // read as one more run). Empty: nothing is moved (the stage rewrites its files).
  std::filesystem::path own_folder, aside_prefix;
  // More checks of the outputs: why they cannot be reused ("" when they can).
  std::function<std::string()> verify;
};

// Runs body() unless <root>/stages/<name>.json finished with ConfigHash(config), every path
// in `outputs` exists and the record vouches for what is there: its results, inputs and
// outputs have the content hashes it recorded, and content.verify() finds nothing. Then
// the recorded results are returned with *skipped = true. With another hash recorded,
// `stage_dir` (if it exists) is first renamed to <stage_dir>.stale-<old hash>; with the same
// hash but content that changed (the results edited, an input or output file altered,
// missing or added), stderr says which and the stage reruns after its outputs are moved
// aside to <stage_dir>.stale-<hash>-changed (or content.own_folder to
// <content.aside_prefix><hash>-changed; nothing is deleted). A finished record with the same
// hash but no content hashes (written by an older terrafe) is adopted as it is: stderr says
// so and the hashes of what is there now are added to it. The record is written
// (atomically) before body() runs, unfinished, and again, with the content hashes, when it
// returns.
// The record as written (atomically) and read back; nullopt when there is none; a
// corrupt record is an InputError naming the file.
void WriteStageRecord(const std::filesystem::path& root, const StageRecord& record);
std::optional<StageRecord> ReadStageRecord(const std::filesystem::path& root, const std::string& name);
// Why a finished record with the configuration's hash cannot be reused as it is ("": it
// can; a record without content hashes is judged by content.verify() alone).
std::string WhyStageStale(const std::filesystem::path& root, const StageRecord& record, const StageContent& content);
// True when <root>/stages/<name>.json finished with ConfigHash(config), every output exists
// and WhyStageStale finds nothing (the condition under which RunStage skips).
bool StageFinished(const std::filesystem::path& root, const std::string& name, const nlohmann::json& config,
                   const std::vector<std::filesystem::path>& outputs, const StageContent& content = {});

StageRecord RunStage(const std::filesystem::path& root, const std::string& name, const nlohmann::json& config,
                     const std::filesystem::path& stage_dir, const std::vector<std::filesystem::path>& outputs,
                     const std::function<nlohmann::json()>& body, bool* skipped, const StageContent& content = {});

// The report's claims table, from the stages' results (any may be null: "not run").
struct Claim {
  std::string paper;     // the claim as the paper states it
  std::string measured;  // terrafe's figure
  std::string verdict;   // "holds" | "does not hold" | "not run"
};
std::vector<Claim> EvaluateClaims(const nlohmann::json& eval, const nlohmann::json& adapt, const nlohmann::json& kstep,
                                  const nlohmann::json& navigate);
std::string FormatClaimsTable(const std::vector<Claim>& claims);

}  // namespace terrafe::experiments
