#include "terrafe/experiments/one_step_eval.h"

#include <fmt/format.h>

#include "terrafe/core/file_io.h"
#include "terrafe/data/dataset.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/models/checkpoint.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

fs::path ResolveCheckpointDir(const fs::path& dir) {
  if (fs::exists(dir / "manifest.json")) return dir;
  if (fs::exists(dir / "checkpoint" / "manifest.json")) return dir / "checkpoint";
  throw models::CheckpointError(dir.string() + ": not a checkpoint (no manifest.json in it or in checkpoint/)");
}

OneStepTable EvaluateCheckpoints(const std::vector<fs::path>& checkpoint_dirs, const std::vector<std::string>& labels,
                                 const std::vector<data::TransitionSet>& sets, const train::OneStepOptions& options) {
  OneStepTable table;
  std::vector<models::LoadedModel> loaded;
  for (std::size_t i = 0; i < checkpoint_dirs.size(); ++i) {
    loaded.push_back(models::LoadCheckpoint(ResolveCheckpointDir(checkpoint_dirs[i])));
    table.models.push_back(i < labels.size() ? labels[i] : checkpoint_dirs[i].filename().string());
  }
  for (const auto& merged : data::MergeByScene(sets)) {
    if (merged.transitions.size() <= static_cast<std::size_t>(options.num_examples)) continue;
    table.scenes.push_back(merged.scene);
    table.roles.push_back(PaperSceneRole(merged.scene));
    std::vector<double> row;
    long queries = 0;
    for (const auto& model : loaded) {
      const auto result = train::EvaluateOneStep(model.bases, merged.transitions, options);
      row.push_back(result.mse);
      queries = result.num_queries;
    }
    table.num_queries.push_back(queries);
    table.mse.push_back(std::move(row));
  }
  return table;
}

std::string FormatOneStepTable(const OneStepTable& table) {
  std::string out = fmt::format("{:<16} {:<16} {:>8}", "scene", "role", "queries");
  for (const auto& model : table.models) out += fmt::format(" {:>14}", model);
  out += "\n";
  for (std::size_t s = 0; s < table.scenes.size(); ++s) {
    out += fmt::format("{:<16} {:<16} {:>8}", table.scenes[s], table.roles[s], table.num_queries[s]);
    for (double v : table.mse[s]) out += fmt::format(" {:>14.6g}", v);
    out += "\n";
  }
  return out;
}

void WriteOneStepCsv(const fs::path& path, const OneStepTable& table) {
  std::string out = "scene,role,queries";
  for (const auto& model : table.models) out += ",mse_" + model;
  out += "\n";
  for (std::size_t s = 0; s < table.scenes.size(); ++s) {
    out += fmt::format("{},{},{}", table.scenes[s], table.roles[s], table.num_queries[s]);
    for (double v : table.mse[s]) out += fmt::format(",{:.9g}", v);
    out += "\n";
  }
  WriteFileAtomically(path, out);
}

}  // namespace terrafe::experiments
