// ALPaCA meta-training with LibTorch (see terrafe/train/meta_trainer.h).
#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <iostream>

#include "meta_common.h"
#include "meta_torch.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/core/progress.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/alpaca_model.h"
#include "terrafe/train/meta_trainer.h"

namespace terrafe::train {
namespace fs = std::filesystem;

namespace {

struct AlpacaParams {
  std::vector<torch::Tensor> weights, biases;  // weight [out, in]
  torch::Tensor prior_mean;                    // [m, 6] float64
  torch::Tensor chol_lower;                    // [m, m] float64 (strictly lower part used)
  torch::Tensor log_diag;                      // [m] float64
  torch::Tensor log_noise;                     // [6] float64

  std::vector<torch::Tensor> All() const {
    std::vector<torch::Tensor> all = weights;
    all.insert(all.end(), biases.begin(), biases.end());
    all.push_back(prior_mean);
    all.push_back(chol_lower);
    all.push_back(log_diag);
    all.push_back(log_noise);
    return all;
  }
  torch::Tensor PriorPrecision() const {
    const auto l = torch::tril(chol_lower, -1) + torch::diag(torch::exp(log_diag));
    return torch::matmul(l, l.t());
  }
};

// ψ = dt · φ(s, u): rows [.., 15] -> [.., m] float64.
torch::Tensor Features(const AlpacaParams& p, models::Activation act, const torch::Tensor& rows) {
  torch::Tensor h = rows.slice(-1, 0, 8);
  for (std::size_t l = 0; l < p.weights.size(); ++l) {
    h = torch::matmul(h, p.weights[l].t()) + p.biases[l];
    if (l + 1 < p.weights.size()) h = meta::Activate(h, act);
  }
  return (h * rows.slice(-1, 8, 9)).to(torch::kFloat64);
}

// Mean 6-D NLL of the queries under the posterior of the contexts: batch [B, n + q, 15].
torch::Tensor NegativeLogLikelihood(const AlpacaParams& p, models::Activation act, const torch::Tensor& batch, long n) {
  const auto psi = Features(p, act, batch);
  const auto y = batch.slice(2, 9, 15).to(torch::kFloat64);
  const long b = batch.size(0), m = psi.size(2);
  const auto lambda0 = p.PriorPrecision();
  auto lambda = lambda0.unsqueeze(0).expand({b, m, m});
  auto rhs = torch::matmul(lambda0, p.prior_mean).unsqueeze(0).expand({b, m, 6});
  if (n > 0) {
    const auto pc = psi.slice(1, 0, n), yc = y.slice(1, 0, n);
    lambda = lambda + torch::matmul(pc.transpose(1, 2), pc);
    rhs = rhs + torch::matmul(pc.transpose(1, 2), yc);
  }
  const auto chol = torch::linalg::cholesky(lambda);
  const auto kn = torch::cholesky_solve(rhs, chol);  // [B, m, 6]
  const auto pq = psi.slice(1, n, psi.size(1)), yq = y.slice(1, n, y.size(1));
  const auto mean = torch::matmul(pq, kn);
  const auto solved = torch::cholesky_solve(pq.transpose(1, 2), chol);  // [B, m, q]
  const auto v = 1.0 + (pq.transpose(1, 2) * solved).sum(1);            // [B, q]
  const auto var = v.unsqueeze(2) * torch::exp(p.log_noise).reshape({1, 1, 6});
  const auto nll = 0.5 * (std::log(2.0 * M_PI) + torch::log(var) + (yq - mean).pow(2) / var).sum(2);
  return nll.mean();
}

models::AlpacaModel Export(const AlpacaParams& p, const AlpacaTrainerOptions& o) {
  torch::NoGradGuard no_grad;
  models::AlpacaModel m;
  m.hidden = o.hidden;
  m.activation = o.activation;
  m.feature_dim = o.feature_dim;
  m.features.activation = o.activation;
  for (std::size_t l = 0; l < p.weights.size(); ++l) {
    const auto w = p.weights[l].contiguous();
    const auto bias = p.biases[l].contiguous();
    models::DenseLayer layer;
    layer.weight = Eigen::Map<const models::RowMatrixXf>(w.data_ptr<float>(), w.size(0), w.size(1));
    layer.bias = Eigen::Map<const Eigen::VectorXf>(bias.data_ptr<float>(), bias.size(0));
    m.features.layers.push_back(std::move(layer));
  }
  const long dim = o.feature_dim;
  const auto mean = p.prior_mean.contiguous();
  m.prior_mean = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      mean.data_ptr<double>(), dim, 6);
  const auto precision = p.PriorPrecision().contiguous();
  Eigen::MatrixXd lambda = Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
      precision.data_ptr<double>(), dim, dim);
  m.prior_precision = 0.5 * (lambda + lambda.transpose());
  const auto noise = torch::exp(p.log_noise).contiguous();
  for (int c = 0; c < 6; ++c) m.noise_variance(c) = noise.data_ptr<double>()[c];
  return m;
}

}  // namespace

MetaTrainSummary TrainAlpaca(const AlpacaTrainerOptions& options, const std::vector<SceneData>& scenes,
                             const fs::path& out_dir, bool show_progress) {
  Validate(options);
  const long n_max = options.max_context, q = options.query_points;
  const auto usable = meta::UsableScenes(scenes, 2, "ALPaCA training");
  const nlohmann::json options_json = options;
  const std::string fingerprint = FingerprintData(scenes);
  auto start_run = meta::StartRun("alpaca", models::kAlpacaManifestName, options_json, options.steps,
                                  options.num_threads, options.seed, usable, fingerprint, out_dir);
  MetaTrainSummary summary = start_run.summary;
  if (summary.already_complete) return summary;
  const fs::path checkpoint_dir = summary.checkpoint_dir;
  const auto& packed = start_run.packed;
  const auto& var = start_run.variance;

  AlpacaParams p;
  std::vector<int> widths{models::ModelConfig::kInputDim};
  widths.insert(widths.end(), options.hidden.begin(), options.hidden.end());
  widths.push_back(options.feature_dim);
  for (auto& [weight, bias] : meta::UniformLayers(widths)) {
    p.weights.push_back(weight);
    p.biases.push_back(bias);
  }
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const long m = options.feature_dim;
  p.prior_mean = torch::zeros({m, 6}, f64).requires_grad_();
  p.chol_lower = torch::zeros({m, m}, f64).requires_grad_();
  // Λ0 = 0.1 I at the start: the prior weighs like a few transitions (ψ ~ dt·φ ~ 0.1).
  p.log_diag = torch::full({m}, 0.5 * std::log(0.1), f64).requires_grad_();
  std::vector<double> log_var;
  for (int c = 0; c < 6; ++c) log_var.push_back(std::log(var[c]));
  p.log_noise = torch::tensor(log_var, f64).requires_grad_();
  torch::optim::Adam adam(p.All(), torch::optim::AdamOptions(options.learning_rate));

  std::vector<meta::LossRow> rows;
  double interval_sum = 0.0;
  long interval_count = 0;
  const auto start = std::chrono::steady_clock::now();
  std::unique_ptr<ProgressBar> progress;
  if (show_progress) progress = std::make_unique<ProgressBar>("train alpaca", options.steps);
  for (long step = 0; step < options.steps; ++step) {
    Rng rng = Rng(options.seed).Fork(static_cast<std::uint64_t>(step) + 1);
    const long n = rng.UniformInt(0, n_max);
    std::vector<torch::Tensor> parts;
    for (long f = 0; f < options.functions_per_batch; ++f) {
      const auto scene = static_cast<std::size_t>(rng.UniformInt(0, static_cast<long>(packed.size()) - 1));
      std::vector<long> idx(static_cast<std::size_t>(n + q));
      for (auto& i : idx) i = rng.UniformInt(0, packed[scene].size(0) - 1);
      parts.push_back(packed[scene].index_select(0, torch::tensor(idx, torch::kLong)));
    }
    const auto loss = NegativeLogLikelihood(p, options.activation, torch::stack(parts), n);
    const double value = loss.item<double>();
    if (!std::isfinite(value)) {
      throw TrainingError("ALPaCA training step " + std::to_string(step + 1) + ": the loss is not finite (" +
                          std::to_string(value) + "); lower learning_rate");
    }
    adam.zero_grad();
    loss.backward();
    torch::nn::utils::clip_grad_norm_(p.All(), options.grad_clip_norm);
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
  models::AlpacaModel model = Export(p, options);
  model.step = options.steps;
  model.training = options_json;
  model.data_fingerprint = fingerprint;
  meta::WriteLossMetrics(out_dir / "metrics.csv", rows);
  models::WriteAlpacaModel(checkpoint_dir, model);
  summary.steps_done = options.steps;
  summary.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  summary.first_loss = rows.front().loss;
  summary.final_loss = rows.back().loss;
  return summary;
}

}  // namespace terrafe::train
