#include "terrafe/experiments/one_step_eval.h"

#include <algorithm>
#include <optional>

#include <fmt/format.h>

#include "terrafe/core/file_io.h"
#include "terrafe/core/statistics.h"
#include "terrafe/data/dataset.h"
#include "terrafe/data/split.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

std::vector<std::string> TrainedScenes(const fs::path& model_dir) {
  TrainingProvenance p;
  return ReadTrainingProvenance(ResolveCheckpointDir(model_dir), &p) ? p.train_scenes : std::vector<std::string>{};
}

OneStepTable EvaluateCheckpoints(const std::vector<fs::path>& checkpoint_dirs, const std::vector<std::string>& labels,
                                 const std::vector<data::TransitionSet>& sets, const train::OneStepOptions& options,
                                 const std::vector<std::string>& heldout) {
  OneStepTable table;
  std::vector<models::LoadedModel> loaded;
  std::vector<std::optional<TrainingProvenance>> provenance;
  for (std::size_t i = 0; i < checkpoint_dirs.size(); ++i) {
    const fs::path dir = ResolveCheckpointDir(checkpoint_dirs[i]);
    loaded.push_back(train::LoadCheckpoint(dir));
    TrainingProvenance p;
    provenance.push_back(ReadTrainingProvenance(dir, &p) ? std::optional(p) : std::nullopt);
    table.models.push_back(i < labels.size() ? labels[i] : checkpoint_dirs[i].filename().string());
  }
  const auto groups = data::GroupByScene(sets);
  for (const auto& scene : heldout) {
    if (groups.count(scene) == 0) {
      std::string known;
      for (const auto& [name, unused] : groups) known += (known.empty() ? "" : ", ") + name;
      throw std::invalid_argument("held-out scene '" + scene + "' is not in the data (scenes found: " + known + ")");
    }
    for (std::size_t m = 0; m < provenance.size(); ++m) {
      const auto& p = provenance[m];
      if (p && std::find(p->train_scenes.begin(), p->train_scenes.end(), scene) != p->train_scenes.end()) {
        throw std::invalid_argument("held-out scene '" + scene + "': " + checkpoint_dirs[m].string() +
                                    " was trained on it (its data.json)");
      }
    }
  }
  for (const auto& merged : data::MergeByScene(sets)) {
    // A scene a model was trained on is scored on that model's held-out test split only.
    std::vector<std::vector<data::Transition>> per_model(loaded.size());
    bool trained_on = false;
    for (std::size_t m = 0; m < loaded.size(); ++m) {
      const auto& p = provenance[m];
      if (p && std::find(p->train_scenes.begin(), p->train_scenes.end(), merged.scene) != p->train_scenes.end()) {
        trained_on = true;
        for (const auto& part : data::SplitTrainTest(groups.at(merged.scene), p->split).test) {
          per_model[m].insert(per_model[m].end(), part.transitions.begin(), part.transitions.end());
        }
      } else {
        per_model[m] = merged.transitions;
      }
    }
    const auto too_small = [&](const std::vector<data::Transition>& t) {
      return t.size() <= static_cast<std::size_t>(options.num_examples);
    };
    if (std::any_of(per_model.begin(), per_model.end(), too_small)) {
      std::string why = merged.scene + ": too few transitions for " + std::to_string(options.num_examples) +
                        " examples + 1 query (";
      for (std::size_t m = 0; m < loaded.size(); ++m) {
        why += (m ? ", " : "") + table.models[m] + " has " + std::to_string(per_model[m].size());
        if (per_model[m].size() != merged.transitions.size()) why += " in its test split";
      }
      table.dropped.push_back(why + "; lower --examples to evaluate it)");
      continue;
    }
    table.scenes.push_back(merged.scene);
    table.roles.push_back(EvaluationRole(merged.scene, trained_on, heldout));
    std::vector<double> row;
    long queries = 0;
    for (std::size_t m = 0; m < loaded.size(); ++m) {
      const auto result = train::EvaluateOneStep(loaded[m].bases, per_model[m], options);
      row.push_back(result.mse);
      queries = result.num_queries;
    }
    table.num_queries.push_back(queries);
    table.mse.push_back(std::move(row));
  }
  return table;
}

OneStepSummary SummarizeByLabel(const OneStepTable& table) {
  OneStepSummary summary;
  std::vector<std::vector<std::size_t>> members;
  for (std::size_t m = 0; m < table.models.size(); ++m) {
    const auto it = std::find(summary.labels.begin(), summary.labels.end(), table.models[m]);
    if (it == summary.labels.end()) {
      summary.labels.push_back(table.models[m]);
      members.push_back({m});
    } else {
      members[static_cast<std::size_t>(it - summary.labels.begin())].push_back(m);
    }
  }
  for (const auto& group : members) summary.runs.push_back(static_cast<int>(group.size()));
  summary.scenes = table.scenes;
  summary.roles = table.roles;
  for (const auto& row : table.mse) {
    std::vector<double> med, lo, hi;
    for (const auto& group : members) {
      std::vector<double> values;
      for (auto m : group) values.push_back(row[m]);
      std::sort(values.begin(), values.end());
      med.push_back(MedianOfSorted(values));
      lo.push_back(values.front());
      hi.push_back(values.back());
    }
    summary.median.push_back(med);
    summary.min.push_back(lo);
    summary.max.push_back(hi);
  }
  return summary;
}

void WriteOneStepSummaryCsv(const fs::path& path, const OneStepSummary& summary) {
  std::string out = "scene,role";
  for (const auto& label : summary.labels) out += ",median_" + label + ",min_" + label + ",max_" + label;
  out += "\n";
  for (std::size_t s = 0; s < summary.scenes.size(); ++s) {
    out += summary.scenes[s] + "," + summary.roles[s];
    for (std::size_t l = 0; l < summary.labels.size(); ++l) {
      out += fmt::format(",{:.9g},{:.9g},{:.9g}", summary.median[s][l], summary.min[s][l], summary.max[s][l]);
    }
    out += "\n";
  }
  WriteFileAtomically(path, out);
}

std::string FormatOneStepTable(const OneStepTable& table) {
  const OneStepSummary summary = SummarizeByLabel(table);
  if (summary.labels.size() < table.models.size()) {
    std::string out = fmt::format("{:<16} {:<16}", "scene", "role");
    for (std::size_t l = 0; l < summary.labels.size(); ++l) {
      out += fmt::format(" {:>34}", summary.labels[l] + " median [min, max] (" + std::to_string(summary.runs[l]) + ")");
    }
    out += "\n";
    for (std::size_t s = 0; s < summary.scenes.size(); ++s) {
      out += fmt::format("{:<16} {:<16}", summary.scenes[s], summary.roles[s]);
      for (std::size_t l = 0; l < summary.labels.size(); ++l) {
        out += fmt::format(" {:>34}", fmt::format("{:.4g} [{:.4g}, {:.4g}]", summary.median[s][l], summary.min[s][l],
                                                  summary.max[s][l]));
      }
      out += "\n";
    }
    return out;
  }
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
