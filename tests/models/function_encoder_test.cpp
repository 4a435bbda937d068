#include "terrafe/models/function_encoder.h"

#include <gtest/gtest.h>

#include "test_networks.h"

namespace terrafe::models {
namespace {

BasisSet RandomBases(int k, std::uint64_t seed) {
  ModelConfig config;
  config.num_bases = k;
  config.hidden = {32, 32};
  Rng rng(seed);
  std::vector<MlpWeights> nets;
  for (int j = 0; j < k; ++j) nets.push_back(testing::RandomMlp(config, rng));
  return BasisSet(config, std::move(nets));
}

TEST(FunctionEncoder, LeastSquaresRecoversCoefficientsOfAFunctionInTheSpan) {
  FunctionEncoder fe(RandomBases(8, 11));
  Rng rng(12);
  const ModelBatch examples = testing::RandomBatch(rng, 200);
  Eigen::VectorXd truth(8);
  truth << 0.7, -1.2, 0.3, 2.0, -0.4, 0.05, 1.1, -0.8;
  const StateBatch targets = Combine(fe.bases().Increments(examples), truth);
  // λ = 0: the exact solution of the normal equations.
  const auto system = BuildCoefficientSystem(fe.bases().Increments(examples), targets);
  const Eigen::VectorXd alpha = SolveRidge(system, 0.0);
  EXPECT_LT((alpha - truth).norm() / truth.norm(), 1e-5) << alpha.transpose();
  // And the fitted model then predicts unseen points of that function.
  fe.SetCoefficients(alpha);
  const ModelBatch queries = testing::RandomBatch(rng, 50);
  const StateBatch expected = Combine(fe.bases().Increments(queries), truth);
  EXPECT_LT((fe.Predict(queries) - expected).norm() / expected.norm(), 1e-5);
}

TEST(FunctionEncoder, RidgeShrinksTowardZeroAsLambdaGrows) {
  FunctionEncoder fe(RandomBases(4, 5));
  Rng rng(6);
  const ModelBatch examples = testing::RandomBatch(rng, 100);
  const StateBatch targets = Combine(fe.bases().Increments(examples), Eigen::Vector4d(1, -1, 0.5, 2));
  const auto system = BuildCoefficientSystem(fe.bases().Increments(examples), targets);
  double previous = SolveRidge(system, 0.0).norm();
  for (double lambda : {1e-3, 1e-1, 10.0, 1e3}) {
    const double norm = SolveRidge(system, lambda).norm();
    EXPECT_LT(norm, previous) << lambda;
    previous = norm;
  }
}

TEST(FunctionEncoder, AffineFitSumsToOneRecoversAnAffineCombinationAndMinimisesUnderTheConstraint) {
  FunctionEncoder fe(RandomBases(4, 21));
  Rng rng(22);
  const ModelBatch examples = testing::RandomBatch(rng, 150);
  const auto increments = fe.bases().Increments(examples);
  // In the span and affine (0.7 − 1.2 + 0.3 + 1.2 = 1): recovered as the plain fit would.
  const Eigen::Vector4d affine(0.7, -1.2, 0.3, 1.2);
  const auto in_span = BuildCoefficientSystem(increments, Combine(increments, affine));
  const Eigen::VectorXd recovered = SolveAffineRidge(in_span, 0.0);
  EXPECT_LT((recovered - affine).norm(), 1e-5) << recovered.transpose();
  // Not affine (Σ = 2.5): the constrained fit sums to 1 and beats every other affine α on the
  // ridge objective, e.g. the plain fit projected onto the constraint.
  const Eigen::Vector4d free(1.0, -1.0, 0.5, 2.0);
  const auto system = BuildCoefficientSystem(increments, Combine(increments, free));
  const double lambda = 1e-3;
  const Eigen::VectorXd alpha = SolveAffineRidge(system, lambda);
  EXPECT_NEAR(alpha.sum(), 1.0, 1e-12);
  const Eigen::MatrixXd a = system.gram + lambda * Eigen::MatrixXd::Identity(4, 4);
  auto objective = [&](const Eigen::VectorXd& x) { return x.dot(a * x) - 2.0 * system.rhs.dot(x); };
  Eigen::VectorXd projected = SolveRidge(system, lambda);
  projected.array() += (1.0 - projected.sum()) / 4.0;
  EXPECT_LT(objective(alpha), objective(projected));
  for (int j = 0; j < 4; ++j) {
    Eigen::VectorXd moved = alpha;
    moved[j] += 1e-3;
    moved[(j + 1) % 4] -= 1e-3;  // stays affine
    EXPECT_GT(objective(moved), objective(alpha)) << j;
  }
}

TEST(FunctionEncoder, GramMatchesItsDefinition) {
  const BasisSet bases = RandomBases(3, 9);
  Rng rng(10);
  const ModelBatch batch = testing::RandomBatch(rng, 17);
  const auto g = bases.Increments(batch);
  const StateBatch dx = g[0] * 0.5 + g[2];
  const auto system = BuildCoefficientSystem(g, dx);
  for (int j = 0; j < 3; ++j) {
    double f = 0;
    for (int l = 0; l < 3; ++l) {
      double gjl = 0;
      for (int i = 0; i < 17; ++i) gjl += g[j].row(i).dot(g[l].row(i));
      EXPECT_NEAR(system.gram(j, l), gjl / 17, 1e-12);
    }
    for (int i = 0; i < 17; ++i) f += dx.row(i).dot(g[j].row(i));
    EXPECT_NEAR(system.rhs[j], f / 17, 1e-12);
  }
}

TEST(FunctionEncoder, IsPoseInvariant) {
  FunctionEncoder fe(RandomBases(2, 1));
  fe.SetCoefficients(Eigen::Vector2d(1.0, -0.5));
  Rng rng(2);
  ModelBatch batch = testing::RandomBatch(rng, 10);
  const StateBatch a = fe.Predict(batch);
  batch.states.leftCols(3).setRandom();
  EXPECT_EQ(a, fe.Predict(batch));
}

TEST(FunctionEncoder, RejectsBadInput) {
  FunctionEncoder fe(RandomBases(2, 1));
  EXPECT_THROW(fe.SetCoefficients(Eigen::VectorXd::Zero(3)), std::invalid_argument);
  EXPECT_THROW(fe.SetCoefficients(Eigen::Vector2d(NAN, 0)), std::invalid_argument);
  Rng rng(2);
  ModelBatch batch = testing::RandomBatch(rng, 4);
  batch.dt[2] = 0.0;
  EXPECT_THROW(fe.Predict(batch), std::invalid_argument);
  batch = testing::RandomBatch(rng, 4);
  batch.commands.conservativeResize(3, kCommandDim);
  EXPECT_THROW(fe.Predict(batch), std::invalid_argument);
  ModelConfig wrong;
  wrong.num_bases = 3;
  wrong.hidden = {32, 32};
  EXPECT_THROW(BasisSet(wrong, {}), std::invalid_argument);
}

}  // namespace
}  // namespace terrafe::models
