#pragma once
// Figures: terrafe writes a gnuplot script and its data beside every PNG (so a figure
// can be restyled and re-rendered by hand) and renders it with Debian's gnuplot.

#include <filesystem>
#include <string>
#include <vector>

namespace terrafe::experiments {

// Runs `gnuplot script`; throws terrafe::Error naming the script (and gnuplot's
// output) when gnuplot is missing or fails.
void RunGnuplot(const std::filesystem::path& script);

// Training curves of runs written by `terrafe train` (their metrics.csv): one panel per
// evaluation role (in-distribution = mean over the training scenes' test splits,
// interpolation, extrapolation), one line per label with the median over the runs
// sharing it and a min–max band. Writes <png>.dat and <png>.gp beside the PNG.
void PlotTrainingCurves(const std::vector<std::filesystem::path>& run_dirs, const std::vector<std::string>& labels,
                        const std::filesystem::path& png);

}  // namespace terrafe::experiments
