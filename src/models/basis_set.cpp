#include "terrafe/models/basis_set.h"

#include <stdexcept>
#include <string>

#include "terrafe/core/options.h"
#include "terrafe/models/dynamics_model.h"
#include "terrafe/models/rk4.h"

namespace terrafe::models {
namespace {

void Activate(RowMatrixXf& x, Activation activation) {
  switch (activation) {
    case Activation::kRelu: x = x.cwiseMax(0.0f); break;
    case Activation::kTanh: x = x.array().tanh().matrix(); break;
    case Activation::kSilu: x = (x.array() / (1.0f + (-x.array()).exp())).matrix(); break;
  }
}

}  // namespace

RowMatrixXf MlpWeights::Forward(const RowMatrixXf& x) const {
  RowMatrixXf h = x;
  for (std::size_t i = 0; i < layers.size(); ++i) {
    RowMatrixXf next = h * layers[i].weight.transpose();
    next.rowwise() += layers[i].bias.transpose();
    if (i + 1 < layers.size()) Activate(next, activation);
    h = std::move(next);
  }
  return h;
}

BasisSet::BasisSet(ModelConfig config, std::vector<MlpWeights> networks)
    : config_(std::move(config)), bases_(std::move(networks)) {
  Validate(config_);
  if (static_cast<int>(bases_.size()) != config_.NumNetworks()) {
    throw std::invalid_argument("BasisSet: config has k = " + std::to_string(config_.num_bases) +
                                (config_.residual ? " bases and a residual" : "") + " but " +
                                std::to_string(bases_.size()) + " networks were given");
  }
  for (std::size_t j = 0; j < bases_.size(); ++j) {
    const auto& layers = bases_[j].layers;
    if (layers.size() != config_.hidden.size() + 1) {
      throw std::invalid_argument("BasisSet: basis " + std::to_string(j) + " has " + std::to_string(layers.size()) +
                                  " layers, config implies " + std::to_string(config_.hidden.size() + 1));
    }
    int in = ModelConfig::kInputDim;
    for (std::size_t l = 0; l < layers.size(); ++l) {
      const int out = l < config_.hidden.size() ? config_.hidden[l] : ModelConfig::kOutputDim;
      if (layers[l].weight.rows() != out || layers[l].weight.cols() != in || layers[l].bias.size() != out) {
        throw std::invalid_argument("BasisSet: basis " + std::to_string(j) + " layer " + std::to_string(l) +
                                    " has shape [" + std::to_string(layers[l].weight.rows()) + ", " +
                                    std::to_string(layers[l].weight.cols()) + "], expected [" + std::to_string(out) +
                                    ", " + std::to_string(in) + "]");
      }
      in = out;
    }
  }
  if (config_.residual) {
    residual_ = std::move(bases_.back());
    bases_.pop_back();
  }
}

const MlpWeights& BasisSet::residual() const {
  if (!has_residual()) throw std::logic_error("BasisSet::residual: this model has no residual network");
  return residual_;
}

RowMatrixXf BasisSet::VectorField(int j, const RowMatrixXf& states, const RowMatrixXf& commands) const {
  RowMatrixXf input(states.rows(), ModelConfig::kInputDim);
  input.leftCols(kStateDim) = states;
  input.rightCols(kCommandDim) = commands;
  if (j == num_bases() && has_residual()) return residual_.Forward(input);
  return bases_.at(static_cast<std::size_t>(j)).Forward(input);
}

StateBatch BasisSet::NetworkIncrement(const MlpWeights& network, const RowMatrixXf& s, const RowMatrixXf& u,
                                      const Eigen::VectorXf& dt) const {
  auto field = [&](const RowMatrixXf& x) {
    RowMatrixXf input(x.rows(), ModelConfig::kInputDim);
    input.leftCols(kStateDim) = x;
    input.rightCols(kCommandDim) = u;
    return network.Forward(input);
  };
  const RowMatrixXf increment =
      config_.integrator == Integrator::kEuler ? EulerIncrement(s, dt, field) : Rk4Increment(s, dt, field);
  return increment.cast<double>();
}

std::vector<StateBatch> BasisSet::Increments(const ModelBatch& batch) const {
  ValidateBatch(batch);
  // Pose invariance: the model sees [0, 0, 0, vx, vy, wz] whatever the caller passed.
  RowMatrixXf s = batch.states.cast<float>();
  s.leftCols(3).setZero();
  const RowMatrixXf u = batch.commands.cast<float>();
  const Eigen::VectorXf dt = batch.dt.cast<float>();
  std::vector<StateBatch> out;
  out.reserve(bases_.size());
  for (const auto& network : bases_) out.push_back(NetworkIncrement(network, s, u, dt));
  return out;
}

StateBatch BasisSet::ResidualIncrement(const ModelBatch& batch) const {
  ValidateBatch(batch);
  if (!has_residual()) return StateBatch::Zero(batch.states.rows(), kStateDim);
  RowMatrixXf s = batch.states.cast<float>();
  s.leftCols(3).setZero();
  return NetworkIncrement(residual_, s, batch.commands.cast<float>(), batch.dt.cast<float>());
}

BasisSet ResidualAsBasis(const BasisSet& bases) {
  if (!bases.has_residual()) return bases;
  ModelConfig config = bases.config();
  config.residual = false;
  config.num_bases = bases.num_bases() + 1;
  std::vector<MlpWeights> networks;
  networks.reserve(static_cast<std::size_t>(config.num_bases));
  networks.push_back(bases.residual());
  networks.insert(networks.end(), bases.bases().begin(), bases.bases().end());
  return BasisSet(std::move(config), std::move(networks));
}

}  // namespace terrafe::models
