#include "terrafe/control/savitzky_golay.h"

#include <stdexcept>
#include <string>

#include <Eigen/Dense>

namespace terrafe::control {

std::vector<double> SavitzkyGolayCoefficients(int window, int order) {
  if (window < 3 || window % 2 == 0) {
    throw std::invalid_argument("SavitzkyGolayCoefficients: window = " + std::to_string(window) +
                                ": must be odd and >= 3");
  }
  if (order < 0 || order >= window) {
    throw std::invalid_argument("SavitzkyGolayCoefficients: order = " + std::to_string(order) +
                                ": must be in [0, window)");
  }
  const int m = window / 2;
  Eigen::MatrixXd a(window, order + 1);
  for (int i = 0; i < window; ++i) {
    double p = 1.0;
    for (int j = 0; j <= order; ++j) {
      a(i, j) = p;
      p *= static_cast<double>(i - m);
    }
  }
  // Row 0 of (AᵀA)⁻¹Aᵀ: the fitted polynomial's value at the centre (x = 0).
  const Eigen::MatrixXd pinv = (a.transpose() * a).ldlt().solve(a.transpose());
  std::vector<double> c(static_cast<std::size_t>(window));
  for (int i = 0; i < window; ++i) c[static_cast<std::size_t>(i)] = pinv(0, i);
  return c;
}

}  // namespace terrafe::control
