#pragma once
// Meta-training of the two meta-learned adaptation methods with LibTorch:
//
// ALPaCA (models/alpaca_model.h). Each step draws `functions_per_batch` functions (a
// function = random transitions of one training terrain), a context size n uniform in
// [0, max_context] (the same for the batch, so the prior is trained for little data too),
// n context + query_points query transitions per function. Per function the closed-form
// posterior from its context: Λn = Λ0 + ΨcᵀΨc, Kn = Λn⁻¹(ΨcᵀYc + Λ0K̄); the loss is the mean
// negative log-likelihood (6-D, nats per transition, raw units) of the queries under the
// posterior predictive N(Knᵀψ, (1 + ψᵀΛn⁻¹ψ)Σε). Learned: the feature MLP, K̄, Λ0 = LLᵀ
// (L lower triangular with a positive, exp-parametrised diagonal) and log σ². The linear
// algebra runs in float64.
//
// MAML (models/maml_model.h), second order by default (first_order: the first-order
// approximation, the inner gradients detached). Each step draws functions_per_batch
// (terrain, start) pairs: support = `window` consecutive training transitions of that
// terrain from the start, query = the query_points transitions after them (the near future
// of the window, as at run time). Inner loop per function: θ ← θ − inner_lr ∇L_support(θ),
// inner_steps times, from the shared θ0; outer loss: the mean query loss after adaptation,
// back-propagated to θ0 through the inner steps (torch::autograd::grad with create_graph).
// L is the one-step MSE weighted by 1/σ_c², σ_c² the variance of increment component c
// over the training transitions (the run-time loss of adapt::MamlEstimator).
//
// Both write <out>/checkpoint/ (the torch-free runtime form: alpaca.json + weights, or a
// NODE runtime model + maml.json), <out>/metrics.csv (step, wall_s, train_loss) and
// <out>/train_config.json. No resume: an out folder that already holds the same training
// (options and data fingerprint) returns at once; one holding another is refused.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "terrafe/models/model_config.h"
#include "terrafe/train/trainer.h"

namespace terrafe::train {

struct AlpacaTrainerOptions {
  std::vector<int> hidden = {64, 64};
  models::Activation activation = models::Activation::kTanh;
  int feature_dim = 32;
  int steps = 300;
  double learning_rate = 1e-3;
  double grad_clip_norm = 1.0;
  int functions_per_batch = 8;
  int max_context = 40;
  int query_points = 80;
  int log_every = 50;
  std::uint64_t seed = 0;
  int num_threads = 0;
  bool IsValid(std::string* error) const;
};
void to_json(nlohmann::json& j, const AlpacaTrainerOptions& o);
void from_json(const nlohmann::json& j, AlpacaTrainerOptions& o);  // unknown fields throw

struct MamlTrainerOptions {
  std::vector<int> hidden = {64, 64};
  models::Activation activation = models::Activation::kRelu;
  models::Integrator integrator = models::Integrator::kRk4;
  int steps = 300;
  double learning_rate = 1e-3;
  double grad_clip_norm = 1.0;
  int functions_per_batch = 8;
  int window = 40;
  int query_points = 40;
  int inner_steps = 3;
  double inner_lr = 0.1;
  bool first_order = false;
  int log_every = 50;
  std::uint64_t seed = 0;
  int num_threads = 0;
  bool IsValid(std::string* error) const;
};
void to_json(nlohmann::json& j, const MamlTrainerOptions& o);
void from_json(const nlohmann::json& j, MamlTrainerOptions& o);

struct MetaTrainSummary {
  std::string model;  // "alpaca" | "maml"
  long steps_done = 0;
  bool already_complete = false;
  double wall_seconds = 0.0;
  double first_loss = 0.0, final_loss = 0.0;  // mean train loss of the first / last log interval
  std::string checkpoint_dir;
  std::string BriefReport() const;
};

// Throws TrainingError (no usable scene, non-finite loss) or CheckpointError (out holds
// another training).
MetaTrainSummary TrainAlpaca(const AlpacaTrainerOptions& options, const std::vector<SceneData>& scenes,
                             const std::filesystem::path& out_dir, bool show_progress = true);
MetaTrainSummary TrainMaml(const MamlTrainerOptions& options, const std::vector<SceneData>& scenes,
                           const std::filesystem::path& out_dir, bool show_progress = true);

}  // namespace terrafe::train
