#include "terrafe/experiments/datasets.h"

#include <algorithm>
#include <map>
#include <set>
#include <stdexcept>

#include <nlohmann/json.hpp>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/data/dataset.h"
#include "terrafe/data/log_io.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;

const std::vector<std::string>& PaperTrainScenes() {
  static const std::vector<std::string> scenes{"scene0", "scene2", "scene3", "scene4", "scene6", "scene7"};
  return scenes;
}

std::string PaperSceneRole(const std::string& scene) {
  const auto& train = PaperTrainScenes();
  if (std::find(train.begin(), train.end(), scene) != train.end()) return "in_distribution";
  if (scene == "scene5") return "interpolation";
  if (scene == "scene1") return "extrapolation";
  return "heldout";
}

std::string EvaluationRole(const std::string& scene, bool trained_on, const std::vector<std::string>& heldout) {
  if (trained_on) return "in_distribution";
  if (!heldout.empty()) {
    return std::find(heldout.begin(), heldout.end(), scene) != heldout.end() ? "heldout" : "other";
  }
  const std::string role = PaperSceneRole(scene);
  return role == "in_distribution" ? "heldout" : role;
}

std::vector<fs::path> ExpandRunDirs(const std::vector<fs::path>& paths, std::vector<std::string>* skipped) {
  std::vector<fs::path> runs;
  for (const auto& path : paths) {
    if (fs::is_regular_file(path / data::kOdomFileName)) {
      runs.push_back(path);
      continue;
    }
    if (!fs::is_directory(path)) throw InputError(path.string(), 0, "", "no such directory");
    std::vector<fs::path> children;
    std::vector<fs::path> not_runs;
    for (const auto& entry : fs::directory_iterator(path)) {
      if (!entry.is_directory()) continue;
      if (fs::is_regular_file(entry.path() / data::kOdomFileName)) {
        children.push_back(entry.path());
      } else {
        not_runs.push_back(entry.path());
      }
    }
    if (children.empty()) {
      throw InputError(path.string(), 0, "", "neither a run folder (no odom.csv) nor a folder of runs");
    }
    std::sort(children.begin(), children.end());
    std::sort(not_runs.begin(), not_runs.end());
    for (const auto& dir : not_runs) {
      if (skipped == nullptr) break;
      bool nested = false;
      std::error_code ec;
      for (const auto& entry : fs::directory_iterator(dir, ec)) {
        nested = nested || (entry.is_directory() && fs::is_regular_file(entry.path() / data::kOdomFileName));
      }
      skipped->push_back(dir.string() + (nested ? ": holds runs one level deeper (name it to include them)"
                                                : ": not a run (no odom.csv)"));
    }
    runs.insert(runs.end(), children.begin(), children.end());
  }
  return runs;
}

LoadedRuns LoadRuns(const std::vector<fs::path>& run_dirs, const data::PreprocessOptions& options) {
  LoadedRuns loaded;
  std::map<std::string, fs::path> labelled_by_name;  // scene label -> the folder it was taken from
  for (const auto& dir : run_dirs) {
    const DrivingLog log = data::ReadDrivingLog(dir, nullptr, options.command_limits);
    data::PreprocessOptions run_options = options;
    if (run_options.scene.empty() && log.triggers.empty()) {
      run_options.scene = dir.filename().string();
      const auto [it, inserted] = labelled_by_name.emplace(run_options.scene, dir);
      std::error_code ec;
      if (!inserted && !fs::equivalent(it->second, dir, ec)) {
        throw InputError(dir.string(), 0, "",
                         "labelled scene '" + run_options.scene + "' by its folder name, as is " +
                             it->second.string() +
                             ": the two runs would be merged into one scene; rename one folder or give one of them");
      }
    }
    data::PreprocessReport report;
    auto sets = data::BuildTransitionSets(log, run_options, &report);
    loaded.sets.insert(loaded.sets.end(), std::make_move_iterator(sets.begin()), std::make_move_iterator(sets.end()));
    loaded.reports.push_back(std::move(report));
  }
  return loaded;
}

LearningData BuildLearningData(const std::vector<data::TransitionSet>& sets, const std::vector<std::string>& train_scenes,
                               const data::SplitOptions& split) {
  const auto groups = data::GroupByScene(sets);
  LearningData out;
  std::set<std::string> train_set(train_scenes.begin(), train_scenes.end());
  for (const auto& scene : train_scenes) {
    const auto it = groups.find(scene);
    if (it == groups.end()) {
      std::string known;
      for (const auto& [name, unused] : groups) known += (known.empty() ? "" : ", ") + name;
      throw std::invalid_argument("training scene '" + scene + "' is not in the data (scenes found: " + known + ")");
    }
    const auto parts = data::SplitTrainTest(it->second, split);
    train::SceneData scene_data;
    scene_data.scene = scene;
    for (const auto& s : parts.train) scene_data.train.insert(scene_data.train.end(), s.transitions.begin(), s.transitions.end());
    for (const auto& s : parts.test) scene_data.test.insert(scene_data.test.end(), s.transitions.begin(), s.transitions.end());
    out.eval_sets.push_back({scene, "in_distribution", scene_data.test});
    out.train_scenes.push_back(std::move(scene_data));
  }
  for (const auto& [scene, scene_sets] : groups) {
    if (train_set.count(scene) != 0) continue;
    train::EvalSet eval{scene, PaperSceneRole(scene), {}};
    if (eval.role == "in_distribution") eval.role = "heldout";
    for (const auto& s : scene_sets) eval.transitions.insert(eval.transitions.end(), s.transitions.begin(), s.transitions.end());
    out.eval_sets.push_back(std::move(eval));
  }
  return out;
}

std::vector<std::string> DropEvalSetsTooSmall(std::vector<train::EvalSet>* eval_sets, int num_examples) {
  std::vector<std::string> warnings;
  const auto needed = static_cast<std::size_t>(std::max(num_examples, 0)) + 1;
  std::vector<train::EvalSet> kept;
  for (auto& set : *eval_sets) {
    if (set.transitions.size() >= needed) {
      kept.push_back(std::move(set));
      continue;
    }
    warnings.push_back("evaluation set '" + set.name + "' (" + set.role + ") has " +
                       std::to_string(set.transitions.size()) + " transitions, the in-training evaluation needs " +
                       std::to_string(needed) + " (" + std::to_string(num_examples) +
                       " examples + 1 query): not evaluated during training");
  }
  *eval_sets = std::move(kept);
  return warnings;
}

void WriteTrainingProvenance(const fs::path& path, const TrainingProvenance& p) {
  const nlohmann::json json{{"train_scenes", p.train_scenes},
                            {"split", {{"train_fraction", p.split.train_fraction}, {"seed", p.split.seed},
                                       {"contiguous", p.split.contiguous}}},
                            {"runs", p.runs},
                            {"loading", {{"initial_scene", p.loading.initial_scene},
                                         {"max_command_speed_mps", p.loading.command_limits.max_linear_mps},
                                         {"max_command_yaw_rate_rps", p.loading.command_limits.max_angular_rps},
                                         {"recover_sample_times", p.loading.sample_times.enabled}}}};
  WriteFileAtomically(path, json.dump(2) + "\n");
}

bool ReadTrainingProvenance(const fs::path& model_dir, TrainingProvenance* provenance) {
  fs::path path = model_dir / "data.json";
  if (!fs::exists(path)) path = model_dir.parent_path() / "data.json";
  if (!fs::exists(path)) return false;
  try {
    const auto json = nlohmann::json::parse(ReadFile(path));
    provenance->train_scenes = json.at("train_scenes").get<std::vector<std::string>>();
    provenance->split.train_fraction = json.at("split").at("train_fraction").get<double>();
    provenance->split.seed = json.at("split").at("seed").get<std::uint64_t>();
    provenance->split.contiguous = json.at("split").value("contiguous", false);
    provenance->runs = json.value("runs", std::vector<std::string>{});
    if (json.contains("loading")) {
      const auto& loading = json.at("loading");
      provenance->loading.initial_scene = loading.value("initial_scene", std::string());
      provenance->loading.command_limits.max_linear_mps =
          loading.value("max_command_speed_mps", provenance->loading.command_limits.max_linear_mps);
      provenance->loading.command_limits.max_angular_rps =
          loading.value("max_command_yaw_rate_rps", provenance->loading.command_limits.max_angular_rps);
      provenance->loading.sample_times.enabled = loading.value("recover_sample_times", true);
    }
  } catch (const nlohmann::json::exception& e) {
    throw InputError(path.string(), 0, "", std::string("malformed training provenance: ") + e.what());
  }
  return true;
}

}  // namespace terrafe::experiments
