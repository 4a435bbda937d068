#pragma once
// Figures: terrafe writes a gnuplot script and its data beside every PNG (so a figure
// can be restyled and re-rendered by hand) and renders it with Debian's gnuplot.

#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/experiments/one_step_eval.h"

namespace terrafe::experiments {

// Runs gnuplot on `script` (spawned with an argument vector, no shell: any character in
// the path is safe); throws terrafe::Error naming the script and saying whether gnuplot
// is missing (not in PATH) or failed (with its output).
void RunGnuplot(const std::filesystem::path& script);

// `text` (a path, a title) as a gnuplot single-quoted string ('a''b' for a'b): inside
// single quotes gnuplot does no backslash processing and no backquote command
// substitution. Throws terrafe::Error for text holding a line break (it would end the
// gnuplot command).
std::string GnuplotQuote(const std::string& text);

// True when at least one value is finite: gnuplot refuses a plot whose every point is
// undefined, and the reason is then the data, not gnuplot.
bool AnyFinite(const std::vector<double>& values);

// Writes the gnuplot `script_text` to `script` (atomically) and renders it; false, with
// the reason in *error, when gnuplot fails (the script stays, to be run by hand).
bool WriteAndRenderGnuplot(const std::filesystem::path& script, const std::string& script_text, std::string* error);

// What the training curves of runs written by `terrafe train` (their metrics.csv) say about
// the scenes a run was not trained on: per run and scene, the lowest one-step MSE over the
// evaluations and its step against the final one, as a markdown table; and, for contrast, the
// mean over the training scenes' test splits. A final/lowest ratio well above 1 on held-out
// scenes while the training scenes keep improving means the bases specialise to the training
// terrains (`terrafe train --keep-best-on`). Throws InputError for a malformed metrics.csv.
std::string FormatHeldOutDuringTraining(const std::vector<std::filesystem::path>& run_dirs);

// Training curves of runs written by `terrafe train` (their metrics.csv): one panel per
// evaluation role (in-distribution = mean over the training scenes' test splits,
// interpolation, extrapolation), one line per label with the median over the runs
// sharing it and a min–max band. Writes <png>.dat and <png>.gp beside the PNG.
void PlotTrainingCurves(const std::vector<std::filesystem::path>& run_dirs, const std::vector<std::string>& labels,
                        const std::filesystem::path& png);

// One-step MSE per scene: scenes on x ordered by iciness θ (pavement → ice, unknown scenes
// last; each tick names the scene and its role, e.g. "scene5\n(interp.)"), one point per
// label at the median with a min–max error bar, log y. Writes <png>.dat (one block per
// label: x median min max scene) and <png>.gp beside the PNG; throws terrafe::Error when
// there is nothing to plot or gnuplot fails.
void PlotErrorPerScene(const OneStepSummary& summary, const std::filesystem::path& png);

// Reads what `terrafe eval` writes: a summary (WriteOneStepSummaryCsv: scene,role,
// median_<L>,min_<L>,max_<L>,...) or a per-model table (WriteOneStepCsv: scene,role,
// queries,mse_<model>,...; models sharing a name are summarised as SummarizeByLabel does).
// Throws InputError naming the file, line and field at fault.
OneStepSummary ReadOneStepSummaryCsv(const std::filesystem::path& path);

}  // namespace terrafe::experiments
