#pragma once
// Order statistics of samples (timings over repetitions, errors over rollouts, metrics over
// seeds): the one definition of the median and the quantiles that terrafe's tables, figures
// and benchmarks quote.
//
// Quantile: linear interpolation between the order statistics at position q·(n − 1) of the
// sorted values (Hyndman & Fan's type 7, the default of NumPy and R): q = 0 is the minimum,
// q = 1 the maximum, q = 0.5 the median. +inf and −inf are allowed (the error of a rollout
// that diverged): a quantile that falls between a finite value and +inf is +inf, and one
// between two equal values is that value. Median: the middle value, or the mean of the two
// middle values for an even count (the type-7 median up to the rounding of the last bit).
//
// Empty samples give NaN, and so does a NaN among the values (NaN has no place in an order;
// a report then shows nan where a model or a run produced one, rather than a number from the
// others or a failed stage). Throws std::invalid_argument for q outside [0, 1] or NaN, and, for
// the *OfSorted forms, for values that are not sorted ascending.

#include <span>
#include <vector>

namespace terrafe {

double Quantile(std::vector<double> values, double q);
double QuantileOfSorted(std::span<const double> sorted, double q);
double Median(std::vector<double> values);
double MedianOfSorted(std::span<const double> sorted);

}  // namespace terrafe
