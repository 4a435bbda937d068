#include "terrafe/models/node_gradient.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace terrafe::models {
namespace {

using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using ConstWeights = Eigen::Map<const RowMatrixXd>;
using Weights = Eigen::Map<RowMatrixXd>;

Eigen::MatrixXd Activate(const Eigen::MatrixXd& z, Activation a) {
  switch (a) {
    case Activation::kRelu: return z.cwiseMax(0.0);
    case Activation::kTanh: return z.array().tanh().matrix();
    case Activation::kSilu: return (z.array() / (1.0 + (-z.array()).exp())).matrix();
  }
  return z;
}

// dσ/dz at z, elementwise.
Eigen::MatrixXd ActivationDerivative(const Eigen::MatrixXd& z, Activation a) {
  switch (a) {
    case Activation::kRelu: return (z.array() > 0.0).cast<double>().matrix();
    case Activation::kTanh: return (1.0 - z.array().tanh().square()).matrix();
    case Activation::kSilu: {
      const Eigen::ArrayXXd s = 1.0 / (1.0 + (-z.array()).exp());
      return (s * (1.0 + z.array() * (1.0 - s))).matrix();
    }
  }
  return z;
}

// One MLP evaluation with what its backward needs.
struct Tape {
  std::vector<Eigen::MatrixXd> inputs;  // input of each layer [N, w_l]
  std::vector<Eigen::MatrixXd> pre;     // pre-activation of each hidden layer
};

Eigen::MatrixXd Forward(const MlpShape& shape, const Eigen::VectorXd& theta, const Eigen::MatrixXd& x, Tape* tape) {
  Eigen::MatrixXd h = x;
  long offset = 0;
  const std::size_t layers = shape.widths.size() - 1;
  for (std::size_t l = 0; l < layers; ++l) {
    const int in = shape.widths[l], out = shape.widths[l + 1];
    const ConstWeights w(theta.data() + offset, out, in);
    const Eigen::Map<const Eigen::VectorXd> b(theta.data() + offset + static_cast<long>(out) * in, out);
    offset += static_cast<long>(out) * (in + 1);
    if (tape) tape->inputs.push_back(h);
    Eigen::MatrixXd z = h * w.transpose();
    z.rowwise() += b.transpose();
    if (l + 1 < layers) {
      if (tape) tape->pre.push_back(z);
      h = Activate(z, shape.activation);
    } else {
      h = std::move(z);
    }
  }
  return h;
}

// Accumulates ∂/∂θ of <dy, f(x)> into grad and returns ∂/∂x.
Eigen::MatrixXd Backward(const MlpShape& shape, const Eigen::VectorXd& theta, const Tape& tape, Eigen::MatrixXd dy,
                         Eigen::VectorXd& grad) {
  const std::size_t layers = shape.widths.size() - 1;
  std::vector<long> offsets(layers);
  long offset = 0;
  for (std::size_t l = 0; l < layers; ++l) {
    offsets[l] = offset;
    offset += static_cast<long>(shape.widths[l + 1]) * (shape.widths[l] + 1);
  }
  for (std::size_t l = layers; l-- > 0;) {
    const int in = shape.widths[l], out = shape.widths[l + 1];
    if (l + 1 < layers) dy = dy.cwiseProduct(ActivationDerivative(tape.pre[l], shape.activation));
    Weights gw(grad.data() + offsets[l], out, in);
    Eigen::Map<Eigen::VectorXd> gb(grad.data() + offsets[l] + static_cast<long>(out) * in, out);
    gw.noalias() += dy.transpose() * tape.inputs[l];
    gb += dy.colwise().sum().transpose();
    const ConstWeights w(theta.data() + offsets[l], out, in);
    dy = dy * w;  // [N, in]
  }
  return dy;
}

void CheckShape(const MlpShape& shape, const Eigen::VectorXd& theta) {
  if (shape.widths.size() < 2 || shape.widths.front() != ModelConfig::kInputDim ||
      shape.widths.back() != ModelConfig::kOutputDim) {
    throw std::invalid_argument("NodeOneStepLoss: the MLP must map 8 inputs to 6 outputs");
  }
  if (theta.size() != shape.NumParameters()) {
    throw std::invalid_argument("NodeOneStepLoss: theta has " + std::to_string(theta.size()) +
                                " values, the shape needs " + std::to_string(shape.NumParameters()));
  }
}

Eigen::MatrixXd Input(const Eigen::MatrixXd& x, const Eigen::MatrixXd& u) {
  Eigen::MatrixXd in(x.rows(), ModelConfig::kInputDim);
  in.leftCols(kStateDim) = x;
  in.rightCols(kCommandDim) = u;
  return in;
}

}  // namespace

long MlpShape::NumParameters() const {
  long n = 0;
  for (std::size_t l = 0; l + 1 < widths.size(); ++l) n += static_cast<long>(widths[l + 1]) * (widths[l] + 1);
  return n;
}

MlpShape ShapeOf(const MlpWeights& mlp) {
  MlpShape s;
  s.activation = mlp.activation;
  if (mlp.layers.empty()) return s;
  s.widths.push_back(static_cast<int>(mlp.layers.front().weight.cols()));
  for (const auto& l : mlp.layers) s.widths.push_back(static_cast<int>(l.weight.rows()));
  return s;
}

Eigen::VectorXd FlattenMlp(const MlpWeights& mlp) {
  const MlpShape shape = ShapeOf(mlp);
  Eigen::VectorXd theta(shape.NumParameters());
  long o = 0;
  for (const auto& l : mlp.layers) {
    Weights(theta.data() + o, l.weight.rows(), l.weight.cols()) = l.weight.cast<double>();
    o += l.weight.size();
    theta.segment(o, l.bias.size()) = l.bias.cast<double>();
    o += l.bias.size();
  }
  return theta;
}

MlpWeights UnflattenMlp(const MlpShape& shape, const Eigen::VectorXd& theta) {
  if (theta.size() != shape.NumParameters()) throw std::invalid_argument("UnflattenMlp: theta size mismatch");
  MlpWeights mlp;
  mlp.activation = shape.activation;
  long o = 0;
  for (std::size_t l = 0; l + 1 < shape.widths.size(); ++l) {
    const int in = shape.widths[l], out = shape.widths[l + 1];
    DenseLayer layer;
    layer.weight = ConstWeights(theta.data() + o, out, in).cast<float>();
    o += static_cast<long>(out) * in;
    layer.bias = theta.segment(o, out).cast<float>();
    o += out;
    mlp.layers.push_back(std::move(layer));
  }
  return mlp;
}

double NodeOneStepLoss(const MlpShape& shape, const Eigen::VectorXd& theta, Integrator integrator,
                       const NodeBatch& batch, const Vector6d& weights, Eigen::VectorXd* gradient) {
  CheckShape(shape, theta);
  const long n = batch.states.rows();
  if (batch.states.cols() != kStateDim || batch.commands.rows() != n || batch.commands.cols() != kCommandDim ||
      batch.targets.rows() != n || batch.targets.cols() != kStateDim || batch.dt.size() != n) {
    throw std::invalid_argument("NodeOneStepLoss: inconsistent batch sizes");
  }
  if (gradient) gradient->setZero(theta.size());
  if (n == 0) return 0.0;
  Eigen::MatrixXd s0 = batch.states;
  s0.leftCols(3).setZero();
  const Eigen::VectorXd& dt = batch.dt;
  const Eigen::VectorXd half = 0.5 * dt;
  const bool want = gradient != nullptr;
  Tape t1, t2, t3, t4;
  Eigen::MatrixXd g;
  Eigen::MatrixXd k1, k2, k3, k4;
  if (integrator == Integrator::kEuler) {
    k1 = Forward(shape, theta, Input(s0, batch.commands), want ? &t1 : nullptr);
    g = dt.asDiagonal() * k1;
  } else {
    k1 = Forward(shape, theta, Input(s0, batch.commands), want ? &t1 : nullptr);
    k2 = Forward(shape, theta, Input(s0 + half.asDiagonal() * k1, batch.commands), want ? &t2 : nullptr);
    k3 = Forward(shape, theta, Input(s0 + half.asDiagonal() * k2, batch.commands), want ? &t3 : nullptr);
    k4 = Forward(shape, theta, Input(s0 + dt.asDiagonal() * k3, batch.commands), want ? &t4 : nullptr);
    g = (dt / 6.0).asDiagonal() * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
  }
  const Eigen::MatrixXd residual = g - batch.targets;
  const double scale = 1.0 / (6.0 * static_cast<double>(n));
  const double loss = scale * (residual.array().square().rowwise() * weights.transpose().array()).sum();
  if (!want) return loss;
  const Eigen::MatrixXd dg = 2.0 * scale * (residual.array().rowwise() * weights.transpose().array()).matrix();
  if (integrator == Integrator::kEuler) {
    Backward(shape, theta, t1, dt.asDiagonal() * dg, *gradient);
    return loss;
  }
  Eigen::MatrixXd dk4 = (dt / 6.0).asDiagonal() * dg;
  Eigen::MatrixXd dk3 = (dt / 3.0).asDiagonal() * dg;
  Eigen::MatrixXd dk2 = dk3;
  Eigen::MatrixXd dk1 = dk4;
  const Eigen::MatrixXd dx4 = Backward(shape, theta, t4, dk4, *gradient);
  dk3 += dt.asDiagonal() * dx4.leftCols(kStateDim);
  const Eigen::MatrixXd dx3 = Backward(shape, theta, t3, dk3, *gradient);
  dk2 += half.asDiagonal() * dx3.leftCols(kStateDim);
  const Eigen::MatrixXd dx2 = Backward(shape, theta, t2, dk2, *gradient);
  dk1 += half.asDiagonal() * dx2.leftCols(kStateDim);
  Backward(shape, theta, t1, dk1, *gradient);
  return loss;
}

Vector6d NodeIncrement(const MlpShape& shape, const Eigen::VectorXd& theta, Integrator integrator,
                       const StateArray& state, const CommandArray& command, double dt) {
  CheckShape(shape, theta);
  Eigen::MatrixXd s0(1, kStateDim), u(1, kCommandDim);
  for (int c = 0; c < kStateDim; ++c) s0(0, c) = c < 3 ? 0.0 : state[c];
  u << command[0], command[1];
  auto f = [&](const Eigen::MatrixXd& x) { return Forward(shape, theta, Input(x, u), nullptr); };
  if (integrator == Integrator::kEuler) return (dt * f(s0)).row(0).transpose();
  const Eigen::MatrixXd k1 = f(s0);
  const Eigen::MatrixXd k2 = f(s0 + 0.5 * dt * k1);
  const Eigen::MatrixXd k3 = f(s0 + 0.5 * dt * k2);
  const Eigen::MatrixXd k4 = f(s0 + dt * k3);
  return (dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)).row(0).transpose();
}

}  // namespace terrafe::models
