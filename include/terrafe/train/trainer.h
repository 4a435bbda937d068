#pragma once
// Training of the function encoder and the neural-ODE baseline with LibTorch, as the
// paper: Adam, gradient clipping, batches of functions (a function = a random subset of
// one terrain's transitions: example points to identify α, query points to score it),
// MSE of the query predictions. Resumable: the checkpoint directory holds the weights,
// the optimizer state and the step; a rerun with the same options continues from it.

#include <array>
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

// The training loss (TrainerOptions::loss, JSON "loss": {...}).
//  horizon_steps = 1 (default): the paper's one-step loss, the MSE of the predicted
//    model-frame increments of the query points (weighted by component_weights).
//  horizon_steps = H > 1: the multi-step loss. A function's queries are windows of H
//    consecutive train transitions of one chain (x_{t+1} of one is the state of the next:
//    one segment, unbroken by the split), ceil(query_points / H) windows per function
//    (a neural ODE: ceil((example_points + query_points) / H)), so a step costs about the
//    network evaluations of the one-step loss. From the logged start state (pose set to
//    0) the model is integrated along the logged commands and dt, composing each
//    predicted increment like the k-step evaluation (ApplyBodyFrameDelta); an FE's α is
//    still the ridge LS fit on the function's example points. The loss is the mean over
//    windows and steps k = 1..H of (1/6) Σ_c w_c (D̂_k,c − D_k,c)², D_k =
//    BodyFrameDelta(x_0, x_k) the displacement from the window start in its body frame
//    (pose, heading change, velocities rotated into the start frame minus v_0). At k = 1,
//    D_1 is the increment: H = 1 is the one-step loss.
//  horizon_schedule_steps: the horizon grows linearly from 1 to H over the first that
//    many training steps (0: H from the first step).
//  backprop_steps: truncated back-propagation through the rollout: the state is detached
//    every that many rollout steps (0: through the whole window).
//  component_weights: w_c for (dx_b, dy_b, dpsi, dvx, dvy, dwz); all 1 by default.
struct LossOptions {
  int horizon_steps = 1;
  int horizon_schedule_steps = 0;
  int backprop_steps = 0;
  std::array<double, 6> component_weights = {1.0, 1.0, 1.0, 1.0, 1.0, 1.0};

  bool IsDefault() const;
  // The horizon of training step `done` (1-based) under the schedule.
  int HorizonAt(long done) const;
  bool operator==(const LossOptions&) const = default;
};

// Which implementation runs the training steps (TrainerOptions::engine, JSON "engine").
//  kLibTorch: the reference trainer (LibTorch autograd and torch::optim::Adam).
//  kNative: terrafe's own engine (train/native_engine.h: oneDNN matmuls, hand-written
//    backward, the same batches, clipping, Adam, checkpoints and metrics); fp32 and the
//    one-step loss only (other options are refused naming them). Checkpoints move freely
//    between the two: a run may resume with the other engine.
enum class TrainEngine { kLibTorch, kNative };
std::string ToString(TrainEngine engine);
TrainEngine ParseTrainEngine(const std::string& name);  // "libtorch" | "native"; throws std::invalid_argument

struct TrainerOptions {
  // Batch bounds: at most kMaxFunctionsPerBatch functions and kMaxBatchPoints points
  // (functions × (example + query points)) per step, ~100× the paper's batch (32 × 1,100).
  static constexpr int kMaxFunctionsPerBatch = 4096;
  static constexpr long kMaxBatchPoints = 4'000'000;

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
  LossOptions loss;             // written to JSON only when not the default (older configs, hashes unchanged)
  TrainEngine engine = TrainEngine::kLibTorch;  // written to JSON only when native (hashes unchanged)
  // The name of an evaluation set (a metrics.csv column without "mse_"): at every evaluation
  // where its one-step MSE is the lowest so far, the model is also saved to out_dir/best/
  // (a checkpoint folder like checkpoint/, without optimizer state, plus best/selection.json).
  // Select on a terrain you do not report: a set you then quote as held out would be tuned
  // on. Empty: off. Written to JSON only when set (hashes unchanged); a resumed run must ask
  // for the same set.
  std::string keep_best_on;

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
  // With keep_best_on: the evaluation kept in best_dir (step 0: none yet, e.g. every MSE NaN).
  long best_step = 0;
  double best_mse = 0.0;
  std::string best_dir;
  std::string BriefReport() const;
};

// Trains into out_dir (checkpoint/, metrics.csv, train_config.json). If
// out_dir/checkpoint exists, resumes from it after checking that the model, the data
// fingerprint and the training options (all but steps and num_threads) match, and
// that the optimizer state has the hash the manifest records. options.steps is the
// total: a checkpoint already at it returns at once (already_complete), one past it
// is refused (a run cannot be shortened). Every file is written atomically; a failed
// write (disk full) throws IoError and leaves the previous checkpoint loadable.
// A resume is refused (CheckpointError) when metrics.csv lacks an evaluation the checkpoint
// made (truncated or deleted: the curve would have a gap), and when checkpoint/ holds a
// committed checkpoint's files (model.json, weights-<n>.bin) but no manifest.json (training
// from step 0 would overwrite it). The manifest carries the train loss of the steps since
// the last evaluation (resume.loss_sum_since_eval, loss_steps_since_eval), so a run stopped
// between two evaluations (Ctrl-C) resumes to the uninterrupted run's metrics.csv, and the
// engines that trained it (resume.engines: [{"engine", "from_step"}]).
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
