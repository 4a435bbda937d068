#include "terrafe/models/function_encoder.h"

#include <stdexcept>
#include <string>

#include <Eigen/Cholesky>

namespace terrafe::models {

CoefficientSystem BuildCoefficientSystem(const std::vector<StateBatch>& increments, const StateBatch& targets) {
  const auto k = static_cast<Eigen::Index>(increments.size());
  const auto n = targets.rows();
  if (k == 0) throw std::invalid_argument("coefficient fit: no bases");
  if (n == 0) throw std::invalid_argument("coefficient fit: no example transitions");
  // Stack each basis' [n, 6] output as one column of length 6n: the Gram matrix is then A^T A / n.
  Eigen::MatrixXd stacked(n * kStateDim, k);
  for (Eigen::Index j = 0; j < k; ++j) {
    if (increments[j].rows() != n) throw std::invalid_argument("coefficient fit: basis/target row counts differ");
    stacked.col(j) = Eigen::Map<const Eigen::VectorXd>(increments[j].data(), n * kStateDim);
  }
  const Eigen::Map<const Eigen::VectorXd> y(targets.data(), n * kStateDim);
  CoefficientSystem system;
  system.gram = (stacked.transpose() * stacked) / static_cast<double>(n);
  system.rhs = (stacked.transpose() * y) / static_cast<double>(n);
  system.count = n;
  return system;
}

Eigen::VectorXd SolveRidge(const CoefficientSystem& system, double lambda) {
  const auto k = system.gram.rows();
  const Eigen::MatrixXd regularised = system.gram + lambda * Eigen::MatrixXd::Identity(k, k);
  Eigen::VectorXd alpha = regularised.ldlt().solve(system.rhs);
  if (!alpha.allFinite()) throw std::runtime_error("coefficient fit: solution is not finite (singular system)");
  return alpha;
}

Eigen::VectorXd SolveAffineRidge(const CoefficientSystem& system, double lambda) {
  const auto k = system.gram.rows();
  const Eigen::LDLT<Eigen::MatrixXd> a((system.gram + lambda * Eigen::MatrixXd::Identity(k, k)).eval());
  const Eigen::VectorXd free = a.solve(system.rhs);
  const Eigen::VectorXd ones_direction = a.solve(Eigen::VectorXd::Ones(k));
  Eigen::VectorXd alpha = free + ones_direction * ((1.0 - free.sum()) / ones_direction.sum());
  if (!alpha.allFinite()) throw std::runtime_error("affine coefficient fit: solution is not finite (singular system)");
  return alpha;
}

StateBatch Combine(const std::vector<StateBatch>& increments, const Eigen::VectorXd& coefficients) {
  if (static_cast<Eigen::Index>(increments.size()) != coefficients.size()) {
    throw std::invalid_argument("Combine: " + std::to_string(increments.size()) + " bases but " +
                                std::to_string(coefficients.size()) + " coefficients");
  }
  StateBatch out = StateBatch::Zero(increments.empty() ? 0 : increments[0].rows(), kStateDim);
  for (std::size_t j = 0; j < increments.size(); ++j) out += coefficients[static_cast<Eigen::Index>(j)] * increments[j];
  return out;
}

BasisEvaluation EvaluateBases(const BasisSet& bases, const ModelBatch& batch) {
  BasisEvaluation out;
  out.increments = bases.Increments(batch);
  out.residual = bases.ResidualIncrement(batch);
  return out;
}

CoefficientSystem BuildCoefficientSystem(const BasisEvaluation& evaluation, const StateBatch& targets) {
  if (evaluation.residual.rows() != targets.rows()) {
    throw std::invalid_argument("coefficient fit: residual/target row counts differ");
  }
  return BuildCoefficientSystem(evaluation.increments, targets - evaluation.residual);
}

StateBatch Combine(const BasisEvaluation& evaluation, const Eigen::VectorXd& coefficients) {
  return evaluation.residual + Combine(evaluation.increments, coefficients);
}

FunctionEncoder::FunctionEncoder(BasisSet bases)
    : bases_(std::move(bases)), coefficients_(Eigen::VectorXd::Zero(bases_.num_bases())) {
  if (bases_.config().kind != ModelKind::kFunctionEncoder) {
    throw std::invalid_argument("FunctionEncoder: the basis set is configured as '" +
                                ToString(bases_.config().kind) + "', not 'fe'");
  }
}

void FunctionEncoder::SetCoefficients(const Eigen::VectorXd& coefficients) {
  if (coefficients.size() != num_bases()) {
    throw std::invalid_argument("FunctionEncoder: expected " + std::to_string(num_bases()) + " coefficients, got " +
                                std::to_string(coefficients.size()));
  }
  if (!coefficients.allFinite()) throw std::invalid_argument("FunctionEncoder: non-finite coefficients");
  coefficients_ = coefficients;
}

Eigen::VectorXd FunctionEncoder::FitCoefficients(const ModelBatch& examples, const StateBatch& targets) {
  const auto system = BuildCoefficientSystem(EvaluateBases(bases_, examples), targets);
  coefficients_ = SolveRidge(system, bases_.config().ridge_lambda);
  return coefficients_;
}

StateBatch FunctionEncoder::DoPredict(const ModelBatch& batch) const {
  return Combine(EvaluateBases(bases_, batch), coefficients_);
}

NeuralOde::NeuralOde(BasisSet network) : network_(std::move(network)) {
  if (network_.config().kind != ModelKind::kNeuralOde || network_.num_bases() != 1) {
    throw std::invalid_argument("NeuralOde: needs a 'node' configuration with exactly one network");
  }
}

StateBatch NeuralOde::DoPredict(const ModelBatch& batch) const { return network_.Increments(batch)[0]; }

}  // namespace terrafe::models
