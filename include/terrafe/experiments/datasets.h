#pragma once
// From run folders on disk to the per-scene training and evaluation data of the
// learning experiments (the paper's protocol: train on chosen scenes with an 80/20
// split within each; every other scene is held out).

#include <filesystem>
#include <string>
#include <vector>

#include "terrafe/data/preprocess.h"
#include "terrafe/data/split.h"
#include "terrafe/data/transition.h"
#include "terrafe/train/trainer.h"

namespace terrafe::experiments {

// The paper's scenes and their roles.
const std::vector<std::string>& PaperTrainScenes();  // scene0, 2, 3, 4, 6, 7
std::string PaperSceneRole(const std::string& scene);  // "in_distribution", "interpolation" (scene5),
                                                       // "extrapolation" (scene1), "heldout"

// The role of a scene in evaluations, claims and reports. "in_distribution" only when a
// model was trained on it (trained_on: from its data.json), never because of its name.
// Otherwise, with `heldout` given (the user's --heldout): "heldout" for the scenes it
// names and "other" for the rest; without it, the paper's names: "interpolation"
// (scene5), "extrapolation" (scene1), "heldout" for any other scene.
std::string EvaluationRole(const std::string& scene, bool trained_on, const std::vector<std::string>& heldout);

// Run folders named by `paths`: a folder holding odom.csv is a run; otherwise each of
// its immediate subfolders holding odom.csv is (sorted by name). Throws InputError
// for a path that is neither. *skipped (may be null): one line per subfolder of a
// folder of runs that was not taken, with why (no odom.csv; runs one level deeper).
std::vector<std::filesystem::path> ExpandRunDirs(const std::vector<std::filesystem::path>& paths,
                                                 std::vector<std::string>* skipped = nullptr);

struct LoadedRuns {
  std::vector<data::TransitionSet> sets;
  std::vector<data::PreprocessReport> reports;
};

// Reads and preprocesses every run. A run without triggers is labelled with
// options.scene if set, else with its folder name; two different folders of one name
// (a/grass, b/grass) would so become one scene: refused (InputError naming both).
LoadedRuns LoadRuns(const std::vector<std::filesystem::path>& run_dirs, const data::PreprocessOptions& options);

struct LearningData {
  std::vector<train::SceneData> train_scenes;
  // In-distribution test split of every training scene ("<scene>"), then every other
  // scene in full ("<scene>"), with the role of PaperSceneRole (or "heldout").
  std::vector<train::EvalSet> eval_sets;
};

// Groups sets by scene, splits each training scene (seeded), collects held-out scenes.
// Throws std::invalid_argument naming a requested training scene that is absent.
LearningData BuildLearningData(const std::vector<data::TransitionSet>& sets,
                               const std::vector<std::string>& train_scenes, const data::SplitOptions& split);

// The in-training evaluation needs more than `num_examples` transitions per set: removes
// the sets that have fewer (a run split into short segments, a scene with a few seconds of
// driving) and returns one warning per removed set, naming it, so training goes on
// without them instead of aborting.
std::vector<std::string> DropEvalSetsTooSmall(std::vector<train::EvalSet>* eval_sets, int num_examples);

// What a model was trained on, written by `terrafe train` as <out>/data.json, so
// evaluations score training scenes on their held-out test split only.
struct TrainingProvenance {
  std::vector<std::string> train_scenes;
  data::SplitOptions split;
  std::vector<std::string> runs;
  // How the logs were loaded (written as "loading": initial_scene, command bounds,
  // sample-time recovery); read back into these fields of PreprocessOptions.
  data::PreprocessOptions loading;
};
void WriteTrainingProvenance(const std::filesystem::path& path, const TrainingProvenance& provenance);
// Looks for data.json in `model_dir` and its parent (for a checkpoint folder);
// returns false when there is none. Throws InputError for a malformed file.
bool ReadTrainingProvenance(const std::filesystem::path& model_dir, TrainingProvenance* provenance);

}  // namespace terrafe::experiments
