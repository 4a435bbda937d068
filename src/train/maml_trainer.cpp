// MAML meta-training of a neural ODE with LibTorch (see terrafe/train/meta_trainer.h).
#include <torch/torch.h>

#include <chrono>
#include <cmath>

#include "meta_common.h"
#include "meta_torch.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/core/progress.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/maml_model.h"
#include "terrafe/models/runtime_model.h"
#include "terrafe/train/meta_trainer.h"

namespace terrafe::train {
namespace fs = std::filesystem;

namespace {

// params: [W0 [out, in], b0, W1, b1, ...]; x [N, 6], u [N, 2] -> [N, 6].
torch::Tensor Field(const std::vector<torch::Tensor>& p, models::Activation act, const torch::Tensor& x,
                    const torch::Tensor& u) {
  torch::Tensor h = torch::cat({x, u}, 1);
  const std::size_t layers = p.size() / 2;
  for (std::size_t l = 0; l < layers; ++l) {
    h = torch::matmul(h, p[2 * l].t()) + p[2 * l + 1];
    if (l + 1 < layers) h = meta::Activate(h, act);
  }
  return h;
}

// The one-step loss of models/node_gradient.h on rows [N, 15].
torch::Tensor Loss(const std::vector<torch::Tensor>& p, const MamlTrainerOptions& o, const torch::Tensor& rows,
                   const torch::Tensor& weights) {
  const auto s0 = torch::cat({torch::zeros({rows.size(0), 3}, rows.options()), rows.slice(1, 3, 6)}, 1);
  const auto u = rows.slice(1, 6, 8), dt = rows.slice(1, 8, 9), y = rows.slice(1, 9, 15);
  auto f = [&](const torch::Tensor& x) { return Field(p, o.activation, x, u); };
  torch::Tensor g;
  if (o.integrator == models::Integrator::kEuler) {
    g = dt * f(s0);
  } else {
    const auto k1 = f(s0);
    const auto k2 = f(s0 + 0.5 * dt * k1);
    const auto k3 = f(s0 + 0.5 * dt * k2);
    const auto k4 = f(s0 + dt * k3);
    g = dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  return ((g - y).pow(2) * weights).sum() / (6.0 * static_cast<double>(rows.size(0)));
}

}  // namespace

MetaTrainSummary TrainMaml(const MamlTrainerOptions& options, const std::vector<SceneData>& scenes,
                           const fs::path& out_dir, bool show_progress) {
  Validate(options);
  const long w = options.window, q = options.query_points;
  const auto usable = meta::UsableScenes(scenes, static_cast<std::size_t>(w + q), "MAML training");
  const nlohmann::json options_json = options;
  const std::string fingerprint = FingerprintData(scenes);
  auto start_run = meta::StartRun("maml", models::kMamlManifestName, options_json, options.steps, options.num_threads,
                                  options.seed, usable, fingerprint, out_dir);
  MetaTrainSummary summary = start_run.summary;
  if (summary.already_complete) return summary;
  const fs::path checkpoint_dir = summary.checkpoint_dir;
  const auto& packed = start_run.packed;
  const auto& var = start_run.variance;
  models::Vector6d loss_weights;
  for (int c = 0; c < 6; ++c) loss_weights(c) = 1.0 / var[static_cast<std::size_t>(c)];
  const auto weights = torch::tensor(std::vector<float>(loss_weights.data(), loss_weights.data() + 6)).reshape({1, 6});

  std::vector<int> widths{models::ModelConfig::kInputDim};
  widths.insert(widths.end(), options.hidden.begin(), options.hidden.end());
  widths.push_back(models::ModelConfig::kOutputDim);
  std::vector<torch::Tensor> theta;
  for (auto& [weight, bias] : meta::UniformLayers(widths)) {
    theta.push_back(weight);
    theta.push_back(bias);
  }
  torch::optim::Adam adam(theta, torch::optim::AdamOptions(options.learning_rate));
  std::vector<meta::LossRow> rows;
  double interval_sum = 0.0;
  long interval_count = 0;
  const auto start = std::chrono::steady_clock::now();
  std::unique_ptr<ProgressBar> progress;
  if (show_progress) progress = std::make_unique<ProgressBar>("train maml", options.steps);
  for (long step = 0; step < options.steps; ++step) {
    Rng rng = Rng(options.seed).Fork(static_cast<std::uint64_t>(step) + 1);
    torch::Tensor outer = torch::zeros({});
    for (long f = 0; f < options.functions_per_batch; ++f) {
      const auto scene = static_cast<std::size_t>(rng.UniformInt(0, static_cast<long>(packed.size()) - 1));
      const long first = rng.UniformInt(0, packed[scene].size(0) - (w + q));
      const auto support = packed[scene].slice(0, first, first + w);
      const auto query = packed[scene].slice(0, first + w, first + w + q);
      std::vector<torch::Tensor> fast = theta;
      for (int s = 0; s < options.inner_steps; ++s) {
        const auto inner = Loss(fast, options, support, weights);
        auto grads = torch::autograd::grad({inner}, fast, {}, /*retain_graph=*/!options.first_order,
                                           /*create_graph=*/!options.first_order);
        for (std::size_t i = 0; i < fast.size(); ++i) {
          fast[i] = fast[i] - options.inner_lr * (options.first_order ? grads[i].detach() : grads[i]);
        }
      }
      outer = outer + Loss(fast, options, query, weights);
    }
    outer = outer / static_cast<double>(options.functions_per_batch);
    const double value = outer.item<double>();
    if (!std::isfinite(value)) {
      throw TrainingError("MAML training step " + std::to_string(step + 1) +
                          ": the loss is not finite; lower "
                          "inner_lr or learning_rate");
    }
    adam.zero_grad();
    outer.backward();
    torch::nn::utils::clip_grad_norm_(theta, options.grad_clip_norm);
    adam.step();
    interval_sum += value;
    ++interval_count;
    const long done = step + 1;
    if (done % options.log_every == 0 || done == options.steps) {
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      rows.push_back({done, wall, interval_sum / static_cast<double>(interval_count)});
      interval_sum = 0.0;
      interval_count = 0;
    }
    if (progress) progress->Update(done);
  }
  if (progress) progress->Finish();
  // θ0 as a standard NODE runtime model, then the inner loop beside it.
  models::ModelConfig config;
  config.kind = models::ModelKind::kNeuralOde;
  config.num_bases = 1;
  config.hidden = options.hidden;
  config.activation = options.activation;
  config.integrator = options.integrator;
  models::MlpWeights mlp;
  mlp.activation = options.activation;
  {
    torch::NoGradGuard no_grad;
    for (std::size_t l = 0; l + 1 < theta.size(); l += 2) {
      const auto wt = theta[l].contiguous();
      const auto bt = theta[l + 1].contiguous();
      models::DenseLayer layer;
      layer.weight = Eigen::Map<const models::RowMatrixXf>(wt.data_ptr<float>(), wt.size(0), wt.size(1));
      layer.bias = Eigen::Map<const Eigen::VectorXf>(bt.data_ptr<float>(), bt.size(0));
      mlp.layers.push_back(std::move(layer));
    }
  }
  meta::WriteLossMetrics(out_dir / "metrics.csv", rows);
  const models::BasisSet node(config, {mlp});
  models::WriteRuntimeModel(checkpoint_dir, node, options.steps, models::ModelPrior{});
  models::MamlSettings settings;
  settings.inner_steps = options.inner_steps;
  settings.inner_lr = options.inner_lr;
  settings.window = options.window;
  settings.first_order = options.first_order;
  settings.loss_weights = loss_weights;
  settings.training = options_json;
  settings.data_fingerprint = fingerprint;
  models::WriteMamlSettings(checkpoint_dir, settings);
  summary.steps_done = options.steps;
  summary.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  summary.first_loss = rows.front().loss;
  summary.final_loss = rows.back().loss;
  return summary;
}

}  // namespace terrafe::train
