#pragma once
// Training of the function encoder and the neural-ODE baseline with LibTorch, as the
// paper: Adam, gradient clipping, batches of functions (a function = a random subset of
// one terrain's transitions: example points to identify α, query points to score it),
// MSE of the query predictions. Resumable: the checkpoint directory holds the weights,
// the optimizer state and the step; a rerun with the same options continues from it.

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "terrafe/core/error.h"
#include "terrafe/data/transition.h"
#include "terrafe/models/model_config.h"

namespace terrafe::train {

struct TrainerOptions {
  models::ModelConfig model;
  int steps = 10000;
  double learning_rate = 1e-3;
  double grad_clip_norm = 1.0;
  int functions_per_batch = 32;
  int example_points = 100;     // per function, for the coefficient fit (FE)
  int query_points = 1000;      // per function, scored by the loss
  int eval_every = 250;         // steps between evaluations (metrics.csv)
  int checkpoint_every = 500;   // steps between checkpoints
  int eval_examples = 100;      // example points for α when evaluating an FE
  int eval_max_queries = 2000;  // query points per evaluation set (subsampled, seeded)
  std::uint64_t seed = 0;
  int num_threads = 0;          // 0: all cores
  bool bf16_matmuls = false;    // bf16 matmuls, fp32 weights, accumulation and integration

  bool IsValid(std::string* error) const;
};
void to_json(nlohmann::json& j, const TrainerOptions& options);
void from_json(const nlohmann::json& j, TrainerOptions& options);  // unknown fields throw

// The transitions of one terrain. Training scenes use `train` for batches and `test`
// for the in-distribution evaluation.
struct SceneData {
  std::string scene;
  std::vector<data::Transition> train;
  std::vector<data::Transition> test;
};

// A set scored at every evaluation: role is "in_distribution", "interpolation",
// "extrapolation" or any label; name becomes the metrics.csv column.
struct EvalSet {
  std::string name;
  std::string role;
  std::vector<data::Transition> transitions;
};

// Training failed at a step (a LibTorch error, a failed ridge solve, a non-finite loss
// or gradient) or its input data cannot be trained on in float32; the message names
// the step or the transition, the terrains involved and what to do.
class TrainingError : public Error {
 public:
  using Error::Error;
};

// How one Train call behaves; not part of the training configuration (never recorded).
struct TrainRunOptions {
  bool show_progress = true;
  // When the checkpoint's optimizer state is missing or fails its hash, continue the
  // weights with a fresh Adam state (recorded in the manifest) instead of refusing.
  bool reset_optimizer = false;
};

struct TrainSummary {
  long steps_done = 0;
  long resumed_from_step = 0;
  bool already_complete = false;  // the checkpoint was already at options.steps: nothing trained
  bool optimizer_reset = false;   // resumed with a fresh Adam state (TrainRunOptions::reset_optimizer)
  double wall_seconds = 0.0;
  double steps_per_second = 0.0;
  double final_train_loss = 0.0;
  std::vector<std::pair<std::string, double>> final_mse;  // per eval set
  std::string checkpoint_dir;
  std::string BriefReport() const;
};

// Trains into out_dir (checkpoint/, metrics.csv, train_config.json). If
// out_dir/checkpoint exists, resumes from it after checking that the model, the data
// fingerprint and the training options (all but steps and num_threads) match, and
// that the optimizer state has the hash the manifest records. options.steps is the
// total: a checkpoint already at it returns at once (already_complete), one past it
// is refused (a run cannot be shortened). Every file is written atomically; a failed
// write (disk full) throws IoError and leaves the previous checkpoint loadable.
// Throws TrainingError for non-finite data or a step that fails.
TrainSummary Train(const TrainerOptions& options, const std::vector<SceneData>& scenes,
                   const std::vector<EvalSet>& eval_sets, const std::filesystem::path& out_dir,
                   const TrainRunOptions& run);
inline TrainSummary Train(const TrainerOptions& options, const std::vector<SceneData>& scenes,
                          const std::vector<EvalSet>& eval_sets, const std::filesystem::path& out_dir,
                          bool show_progress = true) {
  return Train(options, scenes, eval_sets, out_dir, TrainRunOptions{show_progress, false});
}

// Fingerprint of the training transitions (FNV-1a over their bytes, per scene).
std::string FingerprintData(const std::vector<SceneData>& scenes);

}  // namespace terrafe::train
