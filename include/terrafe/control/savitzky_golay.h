#pragma once
// Savitzky–Golay smoothing: the value at the centre of a window of 2m+1 equally spaced
// samples of the least-squares polynomial of degree `order` fitted to the window.
// It is a fixed linear filter y_t = Σ_{j=-m..m} c_j x_{t+j}; the coefficients are the
// first row of (AᵀA)⁻¹Aᵀ with A_ij = (i − m)^j, i = 0..2m, j = 0..order. A polynomial
// of degree <= order passes through unchanged (up to rounding).

#include <vector>

namespace terrafe::control {

// window: odd, >= 3; 0 <= order < window. Throws std::invalid_argument otherwise.
std::vector<double> SavitzkyGolayCoefficients(int window, int order);

}  // namespace terrafe::control
