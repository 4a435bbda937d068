#pragma once
// `terrafe sweep CONFIG.yaml`: a grid of training runs (models × trainer-option variants ×
// seeds) on the same logs, as a job graph (experiments/job_graph.h) run by the local or the
// Slurm executor, then one table of every run's final figures.
//
//   data: [/path/to/logs]          run folders or folders of runs (required)
//   train_scenes: [scene0, scene2] default: the paper's training scenes
//   preset: quick                  trainer preset (smoke | quick | paper)
//   models: [fe, node]             default: both
//   seeds: [0, 1, 2]               default: [0]
//   grid:                          trainer options (train's JSON keys), each a list of values;
//     learning_rate: [1.0e-3, 3.0e-4]   every combination is one variant (v00, v01, ...)
//     steps: [200]
//
// Jobs: train-<variant>-<model>-seed<s> (kind train: models/<variant>/<model>-seed<s>) and
// summary (kind gather: sweep.csv, one row per run: variant, its options, model, seed, steps,
// final train loss, final MSE per evaluation set). Records in <out>/stages/, like reproduce.

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "terrafe/experiments/job_graph.h"

namespace terrafe::experiments {

struct SweepConfig {
  std::vector<std::string> data;
  std::vector<std::string> train_scenes;
  std::string preset = "quick";
  std::vector<std::string> models = {"fe", "node"};
  std::vector<std::uint64_t> seeds = {0};
  std::vector<std::pair<std::string, std::vector<nlohmann::json>>> grid;  // in file order
};

// Reads and validates the YAML file: unknown keys, wrong types, an unknown trainer option or
// model, an empty list are InputError naming file, line and key.
SweepConfig LoadSweepConfig(const std::filesystem::path& yaml_file);
nlohmann::json SweepConfigToJson(const SweepConfig& config);
SweepConfig SweepConfigFromJson(const nlohmann::json& j);

// The variants of the grid, in order: each the trainer-option overrides of one combination.
std::vector<nlohmann::json> SweepVariants(const SweepConfig& config);

JobGraph SweepJobGraph(const SweepConfig& config, const std::filesystem::path& out,
                       const std::filesystem::path& terrafe_binary);
// Holds <out>'s lock, writes <out>/sweep_config.json and <out>/jobs/request.json, runs the graph.
ExecutorReport RunSweep(const SweepConfig& config, const std::filesystem::path& out,
                        const std::filesystem::path& terrafe_binary, const ExecutorOptions& executor);
// One job (`terrafe sweep --out OUT --job ID`).
void RunSweepJob(const std::filesystem::path& out, const std::string& id, int threads);

}  // namespace terrafe::experiments
