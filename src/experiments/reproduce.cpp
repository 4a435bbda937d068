#include "terrafe/experiments/reproduce.h"

#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <sstream>
#include <string_view>

#include "terrafe/control/rollout_engine.h"
#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/core/hash.h"
#include "terrafe/core/progress.h"
#include "terrafe/data/log_io.h"
#include "terrafe/data/preprocess.h"
#include "terrafe/experiments/adapt_curve.h"
#include "terrafe/experiments/collect.h"
#include "terrafe/experiments/compare.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/job_graph.h"
#include "terrafe/experiments/kstep_eval.h"
#include "terrafe/experiments/navigation.h"
#include "terrafe/experiments/one_step_eval.h"
#include "terrafe/experiments/plotting.h"
#include "terrafe/experiments/timelapse.h"
#include "terrafe/experiments/training.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/sim/terrain.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;
using nlohmann::json;

// ---------------------------------------------------------------- configuration

bool ReproduceConfig::IsValid(std::string* error) const {
  auto fail = [&](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (!(minutes_per_scene > 0.0) || !std::isfinite(minutes_per_scene)) return fail("minutes_per_scene must be > 0");
  if (seeds.empty()) return fail("seeds: need at least one");
  const auto& presets = TrainerPresetNames();
  if (std::find(presets.begin(), presets.end(), trainer_preset) == presets.end()) {
    return fail("trainer_preset: smoke, quick or paper");
  }
  if (train_steps < 1) return fail("train_steps must be >= 1");
  if (!train_engine.empty()) {
    try {
      train::ParseTrainEngine(train_engine);
    } catch (const std::invalid_argument&) {
      return fail("train_engine: libtorch, native or empty (the trainer preset's)");
    }
  }
  if (eval_every < 1) return fail("eval_every must be >= 1");
  if (eval_examples < 1) return fail("eval_examples must be >= 1");
  if (adapt_windows.empty()) return fail("adapt_windows: need at least one n");
  for (int n : adapt_windows) {
    if (n < 1) return fail("adapt_windows: every n must be >= 1");
  }
  if (adapt_max_queries < 0) return fail("adapt_max_queries must be >= 0");
  if (kstep_horizon_steps < 1) return fail("kstep_horizon_steps must be >= 1");
  if (kstep_rollouts < 1) return fail("kstep_rollouts must be >= 1");
  if (!(compare_cross_minutes >= 0.0) || compare_cross_minutes > 600.0) {
    return fail("compare_cross_minutes must be in [0, 600] (0: no crossing stream)");
  }
  for (const auto& m : compare_methods) {
    const auto& known = CompareMethodNames();
    if (std::find(known.begin(), known.end(), m) == known.end()) return fail("compare_methods: unknown method '" + m + "'");
    const std::string needs = CompareMethodNeeds(m);
    if (!needs.empty() && needs != "fe" && needs != "node") {
      return fail("compare_methods: '" + m + "' needs " + needs + " models, which reproduce does not train");
    }
  }
  if (nav_trials < 0) return fail("nav_trials must be >= 0");
  if (nav_trials_per_job < 0) return fail("nav_trials_per_job must be >= 0 (0: all trials in one job)");
  if (nav_samples < 1 || nav_horizon < 2 || nav_oracle_samples < 1) return fail("nav_samples/nav_horizon: too small");
  if (!(nav_max_time_s > 0.0)) return fail("nav_max_time_s must be > 0");
  for (const auto& m : nav_models) {
    if (m != "fe" && m != "node" && m != "unicycle" && m != "oracle") {
      return fail("nav_models: '" + m + "' is not fe, node, unicycle or oracle");
    }
  }
  if (nav_precision != "fp32" && nav_precision != "bf16") return fail("nav_precision: fp32 or bf16");
  if (threads < 0) return fail("threads must be >= 0");
  for (const auto& scene : heldout_scenes) {
    if (std::find(train_scenes.begin(), train_scenes.end(), scene) != train_scenes.end() ||
        (train_scenes.empty() && PaperSceneRole(scene) == "in_distribution")) {
      return fail("heldout_scenes: '" + scene + "' is also a training scene");
    }
  }
  return true;
}

ReproduceConfig ReproducePreset(const std::string& name) {
  ReproduceConfig config;  // the defaults are the quick preset
  if (name != "quick" && name != "paper") throw OptionsError("preset: '" + name + "' is not quick or paper");
  // Batch sizes come from the trainer preset of the same name (one definition, training.h).
  config.trainer_preset = name;
  // quick: the quick trainer batch, but 1500 steps (not 300) through the native engine, so that
  // `make demo` stays within ~10 minutes on an idle 2-core machine (README, "Results").
  if (name == "quick") {
    config.train_engine = "native";
    return config;
  }
  // paper: the trainer preset's steps, curve points and engine, unchanged (its stage hashes).
  const train::TrainerOptions trainer = PresetTrainerOptions("fe", name);
  config.train_steps = trainer.steps;
  config.eval_every = trainer.eval_every;
  config.preset = "paper";
  config.minutes_per_scene = 15.0;
  config.seeds = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9};
  config.adapt_max_queries = 2000;
  config.kstep_rollouts = 1000;
  config.compare_cross_minutes = 5.0;
  config.nav_trials = 20;
  config.nav_trials_per_job = 5;
  config.nav_samples = 1000;
  config.nav_horizon = 100;
  config.nav_oracle_samples = 200;
  return config;
}

void to_json(json& j, const ReproduceConfig& c) {
  j = json{{"preset", c.preset},
           {"minutes_per_scene", c.minutes_per_scene},
           {"collect_seed", c.collect_seed},
           {"seeds", c.seeds},
           {"trainer_preset", c.trainer_preset},
           {"train_steps", c.train_steps},
           {"eval_every", c.eval_every},
           {"train_scenes", c.train_scenes},
           {"heldout_scenes", c.heldout_scenes},
           {"terrain_file", c.terrain_file},
           {"initial_scene", c.initial_scene},
           {"eval_examples", c.eval_examples},
           {"adapt_windows", c.adapt_windows},
           {"adapt_max_queries", c.adapt_max_queries},
           {"kstep_scenes", c.kstep_scenes},
           {"kstep_horizon_steps", c.kstep_horizon_steps},
           {"kstep_rollouts", c.kstep_rollouts},
           {"compare_methods", c.compare_methods},
           {"compare_cross_minutes", c.compare_cross_minutes},
           {"timelapse_scene", c.timelapse_scene},
           {"nav_trials", c.nav_trials},
           {"nav_seed", c.nav_seed},
           {"nav_trials_per_job", c.nav_trials_per_job},
           {"nav_samples", c.nav_samples},
           {"nav_horizon", c.nav_horizon},
           {"nav_oracle_samples", c.nav_oracle_samples},
           {"nav_max_time_s", c.nav_max_time_s},
           {"nav_models", c.nav_models},
           {"nav_precision", c.nav_precision},
           {"threads", c.threads}};
  if (!c.train_engine.empty()) j["train_engine"] = c.train_engine;  // only when set: older configs unchanged
}

ReproduceConfig ReproduceConfigFromJson(const json& j, const std::string& source) {
  ReproduceConfig c;
  try {
    for (const auto& [key, value] : j.items()) {
      if (key == "preset") c.preset = value.get<std::string>();
      else if (key == "minutes_per_scene") c.minutes_per_scene = value.get<double>();
      else if (key == "collect_seed") c.collect_seed = value.get<std::uint64_t>();
      else if (key == "seeds") c.seeds = value.get<std::vector<std::uint64_t>>();
      else if (key == "trainer_preset") c.trainer_preset = value.get<std::string>();
      else if (key == "train_steps") c.train_steps = value.get<int>();
      else if (key == "eval_every") c.eval_every = value.get<int>();
      else if (key == "train_engine") c.train_engine = value.get<std::string>();
      else if (key == "train_scenes") c.train_scenes = value.get<std::vector<std::string>>();
      else if (key == "heldout_scenes") c.heldout_scenes = value.get<std::vector<std::string>>();
      else if (key == "terrain_file") c.terrain_file = value.get<std::string>();
      else if (key == "initial_scene") c.initial_scene = value.get<std::string>();
      else if (key == "eval_examples") c.eval_examples = value.get<int>();
      else if (key == "adapt_windows") c.adapt_windows = value.get<std::vector<int>>();
      else if (key == "adapt_max_queries") c.adapt_max_queries = value.get<int>();
      else if (key == "kstep_scenes") c.kstep_scenes = value.get<std::vector<std::string>>();
      else if (key == "kstep_horizon_steps") c.kstep_horizon_steps = value.get<int>();
      else if (key == "kstep_rollouts") c.kstep_rollouts = value.get<int>();
      else if (key == "timelapse_scene") c.timelapse_scene = value.get<std::string>();
      else if (key == "compare_methods") c.compare_methods = value.get<std::vector<std::string>>();
      else if (key == "compare_cross_minutes") c.compare_cross_minutes = value.get<double>();
      else if (key == "nav_trials") c.nav_trials = value.get<int>();
      else if (key == "nav_seed") c.nav_seed = value.get<std::uint64_t>();
      else if (key == "nav_trials_per_job") c.nav_trials_per_job = value.get<int>();
      else if (key == "nav_samples") c.nav_samples = value.get<int>();
      else if (key == "nav_horizon") c.nav_horizon = value.get<int>();
      else if (key == "nav_oracle_samples") c.nav_oracle_samples = value.get<int>();
      else if (key == "nav_max_time_s") c.nav_max_time_s = value.get<double>();
      else if (key == "nav_models") c.nav_models = value.get<std::vector<std::string>>();
      else if (key == "nav_precision") c.nav_precision = value.get<std::string>();
      else if (key == "threads") c.threads = value.get<int>();
      else if (key == "out" || key == "data") continue;  // reproduce_config.json records them beside the config
      else throw InputError(source, 0, key, "unknown key of a reproduce configuration");
    }
  } catch (const json::exception& e) {
    throw InputError(source, 0, "", std::string("not a reproduce configuration: ") + e.what());
  }
  std::string error;
  if (!c.IsValid(&error)) throw InputError(source, 0, "", error);
  return c;
}

// ---------------------------------------------------------------- stages

std::string ConfigHash(const json& config) { return HexDigest(Fnv1a64(config.dump())); }

namespace {

fs::path RecordPath(const fs::path& root, const std::string& name) { return root / "stages" / (name + ".json"); }

std::string ResultsHash(const json& results) { return Sha256Hex(results.dump()); }

// SHA-256 of a file, computed once per process for a file whose size and time are unchanged
// (the driver checks every job's record, and many read the same logs and models).
std::string FileHash(const fs::path& path) {
  struct Entry {
    std::uintmax_t size;
    fs::file_time_type time;
    std::string hash;
  };
  static std::map<std::string, Entry> cache;
  const std::string key = fs::absolute(path).lexically_normal().string();
  const auto size = fs::file_size(path);
  const auto time = fs::last_write_time(path);
  const auto it = cache.find(key);
  if (it != cache.end() && it->second.size == size && it->second.time == time) return it->second.hash;
  std::string hash = Sha256HexOfFile(path);
  cache[key] = {size, time, hash};
  return hash;
}

// A path as a record names it: relative to the output folder when inside it, else absolute.
std::string RecordKey(const fs::path& root, const fs::path& path) {
  const fs::path rel = fs::absolute(path).lexically_normal().lexically_relative(fs::absolute(root).lexically_normal());
  if (!rel.empty() && *rel.begin() != "..") return rel.generic_string();
  return fs::absolute(path).lexically_normal().string();
}

// Every regular file at `path` (a file, or the files under a folder, lock files aside).
void HashTree(const fs::path& root, const fs::path& path, json* hashes) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) {
    (*hashes)[RecordKey(root, path)] = FileHash(path);
    return;
  }
  if (!fs::is_directory(path, ec)) return;
  for (const auto& entry : fs::recursive_directory_iterator(path)) {
    if (!entry.is_regular_file() || entry.path().filename() == FolderLock::kFileName) continue;
    (*hashes)[RecordKey(root, entry.path())] = FileHash(entry.path());
  }
}

// The log files of run folders (or folders of runs), as ExpandRunDirs finds them.
void HashLogs(const fs::path& root, const fs::path& path, json* hashes) {
  auto run = [&](const fs::path& dir) {
    for (const std::string_view name : {data::kOdomFileName, data::kCommandFileName, data::kTriggerFileName}) {
      std::error_code ec;
      if (fs::is_regular_file(dir / name, ec)) (*hashes)[RecordKey(root, dir / name)] = FileHash(dir / name);
    }
  };
  std::error_code ec;
  if (fs::is_regular_file(path / data::kOdomFileName, ec)) return run(path);
  if (!fs::is_directory(path, ec)) return;
  for (const auto& entry : fs::directory_iterator(path)) {
    if (entry.is_directory() && fs::is_regular_file(entry.path() / data::kOdomFileName, ec)) run(entry.path());
  }
}

std::vector<fs::path> HashedOutputs(const fs::path& stage_dir, const std::vector<fs::path>& outputs,
                                    const StageContent& content) {
  if (!content.outputs.empty()) return content.outputs;
  if (!stage_dir.empty()) return {stage_dir};
  return outputs;
}

json InputHashes(const fs::path& root, const StageContent& content) {
  json hashes = json::object();
  for (const auto& p : content.inputs) HashTree(root, p, &hashes);
  for (const auto& p : content.log_inputs) HashLogs(root, p, &hashes);
  for (const auto& id : content.input_records) {
    const auto record = ReadStageRecord(root, id);
    hashes["record:" + id] = record && record->finished ? ResultsHash(record->results) : std::string("none");
  }
  return hashes;
}

json OutputHashes(const fs::path& root, const std::vector<fs::path>& paths) {
  json hashes = json::object();
  for (const auto& p : paths) HashTree(root, p, &hashes);
  return hashes;
}

// The first difference between the hashes a record kept and those of what is there now.
std::string CompareHashes(const json& recorded, const json& now, const std::string& what) {
  for (const auto& [key, hash] : recorded.items()) {
    const std::string name = key.rfind("record:", 0) == 0 ? "the results of stages/" + key.substr(7) + ".json" : key;
    if (!now.contains(key)) return "its " + what + " " + name + " is gone";
    if (now[key] != hash) {
      return "its " + what + " " + name + " changed since it ran (SHA-256 " + now[key].get<std::string>().substr(0, 12) +
             "…, recorded " + hash.get<std::string>().substr(0, 12) + "…)";
    }
  }
  for (const auto& [key, hash] : now.items()) {
    if (!recorded.contains(key)) return "its " + what + " " + key + " is new since it ran";
  }
  return "";
}

// Moves `dir` to the first free <prefix>, <prefix>.2, ... (nothing is deleted).
fs::path MoveAside(const fs::path& dir, const std::string& prefix) {
  fs::path aside = prefix;
  for (int n = 2; fs::exists(aside); ++n) aside = prefix + "." + std::to_string(n);
  fs::create_directories(aside.parent_path());
  fs::rename(dir, aside);
  return aside;
}

}  // namespace

void WriteStageRecord(const fs::path& root, const StageRecord& record) {
  json j = {{"stage", record.name},    {"config_hash", record.hash}, {"finished", record.finished},
            {"wall_s", record.wall_s}, {"config", record.config},    {"results", record.results}};
  if (record.has_content_hashes()) {
    j["results_sha256"] = record.results_sha256;
    j["inputs"] = record.inputs;
    j["outputs"] = record.outputs;
  }
  WriteFileAtomically(RecordPath(root, record.name), j.dump(2) + "\n");
}

std::optional<StageRecord> ReadStageRecord(const fs::path& root, const std::string& name) {
  const fs::path path = RecordPath(root, name);
  if (!fs::exists(path)) return std::nullopt;
  json j;
  try {
    j = json::parse(ReadFile(path));
  } catch (const json::exception& e) {
    throw InputError(path.string(), 0, "", std::string("not a stage record (") + e.what() + "); delete it to rerun");
  }
  StageRecord record;
  record.name = name;
  try {
    record.hash = j.value("config_hash", std::string());
    record.finished = j.value("finished", false);
    record.wall_s = j.value("wall_s", 0.0);
    record.config = j.value("config", json());
    record.results = j.value("results", json());
    record.results_sha256 = j.value("results_sha256", std::string());
    record.inputs = j.value("inputs", json::object());
    record.outputs = j.value("outputs", json::object());
  } catch (const json::exception& e) {
    throw InputError(path.string(), 0, "", std::string("not a stage record (") + e.what() + "); delete it to rerun");
  }
  if (record.has_content_hashes() && (!record.inputs.is_object() || !record.outputs.is_object())) {
    throw InputError(path.string(), 0, "inputs", "must be objects of SHA-256 hashes; delete the record to rerun");
  }
  return record;
}

std::string WhyStageStale(const fs::path& root, const StageRecord& record, const StageContent& content) {
  if (record.has_content_hashes()) {
    if (ResultsHash(record.results) != record.results_sha256) {
      return "its recorded results (stages/" + record.name + ".json) were edited since it ran (their SHA-256 is not "
             "the one recorded with them)";
    }
    if (auto why = CompareHashes(record.inputs, InputHashes(root, content), "input"); !why.empty()) return why;
  }
  if (content.verify) {
    if (auto why = content.verify(); !why.empty()) return why;
  }
  return "";
}

namespace {

std::string WhyNotReusable(const fs::path& root, const StageRecord& record, const fs::path& stage_dir,
                           const std::vector<fs::path>& outputs, const StageContent& content) {
  if (auto why = WhyStageStale(root, record, content); !why.empty()) return why;
  if (!record.has_content_hashes()) return "";
  return CompareHashes(record.outputs, OutputHashes(root, HashedOutputs(stage_dir, outputs, content)), "output");
}

}  // namespace

bool StageFinished(const fs::path& root, const std::string& name, const json& config,
                   const std::vector<fs::path>& outputs, const StageContent& content) {
  const auto previous = ReadStageRecord(root, name);
  if (!previous || !previous->finished || previous->hash != ConfigHash(config) ||
      !std::all_of(outputs.begin(), outputs.end(), [](const fs::path& p) { return fs::exists(p); })) {
    return false;
  }
  if (!WhyStageStale(root, *previous, content).empty()) return false;
  // The files the record lists, as they are now (RunStage, which knows the stage's folder,
  // also notices files added to it).
  for (const auto& [key, hash] : previous->outputs.items()) {
    const fs::path path = fs::path(key).is_absolute() ? fs::path(key) : root / key;
    std::error_code ec;
    if (!fs::is_regular_file(path, ec) || FileHash(path) != hash) return false;
  }
  return true;
}

StageRecord RunStage(const fs::path& root, const std::string& name, const json& config, const fs::path& stage_dir,
                     const std::vector<fs::path>& outputs, const std::function<json()>& body, bool* skipped,
                     const StageContent& content) {
  const std::string hash = ConfigHash(config);
  if (auto previous = ReadStageRecord(root, name)) {
    const bool outputs_there =
        std::all_of(outputs.begin(), outputs.end(), [](const fs::path& p) { return fs::exists(p); });
    if (previous->hash == hash && previous->finished && outputs_there) {
      const std::string why = WhyNotReusable(root, *previous, stage_dir, outputs, content);
      if (why.empty()) {
        if (!previous->has_content_hashes()) {
          // Written before records carried content hashes: adopted as it is, from now on checked.
          previous->results_sha256 = ResultsHash(previous->results);
          previous->inputs = InputHashes(root, content);
          previous->outputs = OutputHashes(root, HashedOutputs(stage_dir, outputs, content));
          WriteStageRecord(root, *previous);
          std::cerr << "reproduce: stage '" << name << "': its record predates content hashes; adopted as it is "
                    << "(the hashes of its inputs and outputs as they are now are added to it; delete "
                    << RecordPath(root, name).string() << " to run the stage again)\n";
        }
        if (skipped) *skipped = true;
        return *previous;
      }
      const fs::path folder = !stage_dir.empty() ? stage_dir : content.own_folder;
      const std::string prefix = !stage_dir.empty() ? stage_dir.string() + ".stale-" : content.aside_prefix.string();
      std::cerr << "reproduce: stage '" << name << "' cannot be reused: " << why << "; running it again";
      if (!folder.empty() && !prefix.empty() && fs::exists(folder)) {
        std::cerr << " (previous outputs moved to " << MoveAside(folder, prefix + hash + "-changed").string() << ")";
      }
      std::cerr << "\n";
    }
    if (previous->hash != hash && !stage_dir.empty() && fs::exists(stage_dir)) {
      fs::path aside = stage_dir;
      aside += ".stale-" + previous->hash;
      if (fs::exists(aside)) fs::remove_all(aside);  // an older copy of the very same stale outputs
      fs::rename(stage_dir, aside);
      std::cerr << "reproduce: stage '" << name << "' configuration changed; previous outputs moved to "
                << aside.string() << "\n";
    }
  }
  if (skipped) *skipped = false;
  StageRecord record;
  record.name = name;
  record.hash = hash;
  record.config = config;
  WriteStageRecord(root, record);  // unfinished: an interruption from here on reruns the stage
  const auto start = std::chrono::steady_clock::now();
  record.results = body();
  record.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  record.finished = true;
  record.results_sha256 = ResultsHash(record.results);
  record.inputs = InputHashes(root, content);
  record.outputs = OutputHashes(root, HashedOutputs(stage_dir, outputs, content));
  WriteStageRecord(root, record);
  return record;
}

// ---------------------------------------------------------------- claims

namespace {

double JsonNumber(const json& j) {
  if (j.is_number()) return j.get<double>();
  return std::numeric_limits<double>::quiet_NaN();  // null (NaN is written as null)
}

std::string Sci(double v) { return std::isfinite(v) ? fmt::format("{:.2e}", v) : std::string("n/a"); }

// results of the eval stage: {"scenes":[{scene, role, median:{label:v}, min:{}, max:{}}]}
double SceneMedian(const json& eval, const std::string& scene, const std::string& label) {
  for (const auto& s : eval.value("scenes", json::array())) {
    if (s.value("scene", std::string()) == scene && s.contains("median") && s["median"].contains(label)) {
      return JsonNumber(s["median"][label]);
    }
  }
  return std::numeric_limits<double>::quiet_NaN();
}

// Scenes of the eval results whose role is one of `roles`, in table order.
std::vector<std::string> ScenesWithRole(const json& eval, const std::vector<std::string>& roles) {
  std::vector<std::string> scenes;
  for (const auto& s : eval.value("scenes", json::array())) {
    if (std::find(roles.begin(), roles.end(), s.value("role", std::string())) != roles.end()) {
      scenes.push_back(s.value("scene", std::string()));
    }
  }
  return scenes;
}

}  // namespace

std::vector<Claim> EvaluateClaims(const json& eval, const json& adapt, const json& kstep, const json& navigate) {
  std::vector<Claim> claims;
  const std::string fe = "FE", node = "NODE";
  const bool have_eval = eval.is_object() && eval.contains("scenes");
  // 1. In-distribution.
  {
    Claim c{"FE ≤ NODE on the in-distribution scenes (one-step MSE)", "", "not run"};
    if (have_eval) {
      int total = 0, wins = 0;
      std::vector<std::string> losses;
      for (const auto& s : eval["scenes"]) {
        if (s.value("role", std::string()) != "in_distribution") continue;
        const std::string scene = s.value("scene", std::string());
        const double f = SceneMedian(eval, scene, fe), n = SceneMedian(eval, scene, node);
        if (!std::isfinite(f) || !std::isfinite(n)) continue;
        ++total;
        if (f <= n)
          ++wins;
        else
          losses.push_back(scene);
      }
      if (total > 0) {
        c.measured = fmt::format("FE ≤ NODE on {}/{} scenes (medians over seeds)", wins, total);
        if (!losses.empty()) c.measured += "; not on " + fmt::format("{}", fmt::join(losses, ", "));
        c.verdict = wins == total ? "holds" : "does not hold";
      }
    }
    claims.push_back(c);
  }
  // 2. Interpolation: NODE degrades, FE does not.
  {
    Claim c{"NODE degrades on the interpolation scene (scene5), FE does not", "", "not run"};
    // The interpolation scene is the one the evaluation gave that role (scene5, untrained).
    const auto interpolation = have_eval ? ScenesWithRole(eval, {"interpolation"}) : std::vector<std::string>{};
    if (have_eval && interpolation.empty()) c.measured = "no interpolation scene (an untrained scene5) in the data";
    if (!interpolation.empty()) {
      const std::string s5 = interpolation.front();
      const double f5 = SceneMedian(eval, s5, fe), n5 = SceneMedian(eval, s5, node);
      double f_in = 0, n_in = 0;
      int count = 0;
      for (const auto& s : eval["scenes"]) {
        if (s.value("role", std::string()) != "in_distribution") continue;
        const std::string scene = s.value("scene", std::string());
        const double f = SceneMedian(eval, scene, fe), n = SceneMedian(eval, scene, node);
        if (std::isfinite(f) && std::isfinite(n)) {
          f_in += f;
          n_in += n;
          ++count;
        }
      }
      if (std::isfinite(f5) && std::isfinite(n5) && count > 0) {
        f_in /= count;
        n_in /= count;
        const double fr = f5 / f_in, nr = n5 / n_in;
        c.measured =
            fmt::format("{0}: FE {1} vs NODE {2} ({3:.1f}×); {0} / in-distribution mean: FE {4:.2f}, NODE {5:.2f}",
                        s5, Sci(f5), Sci(n5), n5 / f5, fr, nr);
        c.verdict = (f5 < n5 && fr < nr) ? "holds" : "does not hold";
      }
    }
    claims.push_back(c);
  }
  // 3. Extrapolation (ice).
  {
    Claim c{"On ice, a terrain no model was trained on (scene1), FE predicts better than NODE", "", "not run"};
    // The held-out scenes are those the evaluation says no model was trained on: scene1
    // (extrapolation) in the paper's roles, the user's --heldout otherwise.
    const auto heldout = have_eval ? ScenesWithRole(eval, {"extrapolation", "heldout"}) : std::vector<std::string>{};
    if (!(heldout.size() == 1 && heldout.front() == "scene1") && !heldout.empty()) {
      c.paper = fmt::format("On terrain no model was trained on ({}), FE predicts better than NODE (the paper: ice, "
                            "scene1)",
                            fmt::join(heldout, ", "));
    }
    if (have_eval && heldout.empty()) c.measured = "no held-out scene in the data";
    std::vector<std::string> parts, losses;
    for (const auto& scene : heldout) {
      const double f1 = SceneMedian(eval, scene, fe), n1 = SceneMedian(eval, scene, node);
      if (!std::isfinite(f1) || !std::isfinite(n1)) continue;
      parts.push_back(fmt::format("{}: FE {} vs NODE {} ({:.1f}×)", scene, Sci(f1), Sci(n1), n1 / f1));
      if (!(f1 < n1)) losses.push_back(scene);
    }
    if (!parts.empty()) {
      c.measured = fmt::format("{}", fmt::join(parts, "; "));
      c.verdict = losses.empty() ? "holds" : fmt::format("does not hold on {}", fmt::join(losses, ", "));
    }
    claims.push_back(c);
  }
  // 4. Online points.
  {
    Claim c{"~5 online points suffice for FE to beat NODE", "", "not run"};
    if (adapt.is_object() && adapt.contains("first_n_beating_node")) {
      std::vector<std::string> parts;
      bool holds = true, any = false;
      for (const auto& [scene, methods] : adapt["first_n_beating_node"].items()) {
        const json& n = methods.value("fe-window", json());
        const json& np = methods.value("fe-window-prior", json());
        parts.push_back(fmt::format("{}: n = {} (window LS), n = {} (with the prior)", scene,
                                    n.is_number() ? std::to_string(n.get<int>()) : std::string("never"),
                                    np.is_number() ? std::to_string(np.get<int>()) : std::string("never")));
        any = true;
        if (!n.is_number() || n.get<int>() > 5) holds = false;
      }
      if (any) {
        c.measured = "smallest n with FE MSE < NODE MSE — " + fmt::format("{}", fmt::join(parts, "; "));
        c.verdict = holds ? "holds" : "does not hold";
      }
    }
    claims.push_back(c);
  }
  // 5. k-step: "final" = FE coefficients from random example transitions of the scene (as
  // the one-step evaluation); "final_preceding" = from the transitions just before the
  // window (what the robot would have online). The verdict needs both.
  {
    Claim c{"FE accumulates less k-step error than NODE over the 10 s horizon", "", "not run"};
    auto compare = [&](const json& finals, std::vector<std::string>* parts, std::vector<std::string>* losses) {
      bool any = false;
      for (const auto& [scene, labels] : finals.items()) {
        const double f = JsonNumber(labels.value(fe, json())), n = JsonNumber(labels.value(node, json()));
        if (!std::isfinite(f) || !std::isfinite(n)) continue;
        any = true;
        parts->push_back(fmt::format("{}: FE {} vs NODE {}", scene, Sci(f), Sci(n)));
        if (!(f < n)) losses->push_back(scene);
      }
      return any;
    };
    if (kstep.is_object() && kstep.contains("final")) {
      std::vector<std::string> parts, losses, parts_pre, losses_pre;
      const bool any = compare(kstep["final"], &parts, &losses);
      const bool any_pre =
          kstep.contains("final_preceding") && compare(kstep["final_preceding"], &parts_pre, &losses_pre);
      if (any) {
        c.measured = fmt::format("median accumulated MSE at {:.0f} s, α from {} random examples — {}",
                                 kstep.value("horizon_s", 10.0), kstep.value("examples", 100),
                                 fmt::format("{}", fmt::join(parts, "; ")));
        if (any_pre) c.measured += fmt::format("; α from the preceding transitions — {}", fmt::join(parts_pre, "; "));
        if (losses.empty() && losses_pre.empty()) {
          c.verdict = "holds";
        } else if (losses.empty()) {
          c.verdict = fmt::format("holds with random examples; not on {} with the preceding transitions",
                                  fmt::join(losses_pre, ", "));
        } else {
          c.verdict = fmt::format("does not hold on {}", fmt::join(losses, ", "));
        }
      }
    }
    claims.push_back(c);
  }
  // 6. Closed loop.
  {
    Claim c{"Closed loop on ice in a forest: FE 0 collisions over 4 trials, NODE 11", "", "not run"};
    if (navigate.is_object() && navigate.contains("models") && navigate["models"].contains(fe) &&
        navigate["models"].contains(node)) {
      const auto& f = navigate["models"][fe];
      const auto& n = navigate["models"][node];
      const int fc = f.value("collisions", -1), nc = n.value("collisions", -1);
      const int trials = f.value("trials", 0);
      // Collision-free counts completed trials only: a robot that never reached its waypoints
      // (safe stops, stuck until the time limit) avoided nothing.
      const int f_completed = f.value("completed", trials), n_completed = n.value("completed", trials);
      c.measured =
          fmt::format("{} trials: FE {} collisions ({} collision-free), NODE {} ({} collision-free)", trials, fc,
                      f.value("collision_free", 0), nc, n.value("collision_free", 0));
      if (f_completed < trials || n_completed < trials) {
        c.measured += fmt::format("; completed: FE {}, NODE {}", f_completed, n_completed);
      }
      c.verdict = (fc == 0 && nc > 0)
                      ? "holds"
                      : (fc <= nc ? "holds in part (FE ≤ NODE, but FE is not collision-free)" : "does not hold");
      if (fc == 0 && nc == 0) c.verdict = "holds in part (both collision-free)";
      if (f_completed < trials) {
        c.verdict = fmt::format("does not hold (FE completed {} of {} trials)", f_completed, trials);
      }
    }
    claims.push_back(c);
  }
  return claims;
}

std::string FormatClaimsTable(const std::vector<Claim>& claims) {
  std::ostringstream out;
  out << "| # | the paper's claim | terrafe measured | verdict |\n|---|---|---|---|\n";
  for (std::size_t i = 0; i < claims.size(); ++i) {
    out << "| " << i + 1 << " | " << claims[i].paper << " | " << (claims[i].measured.empty() ? "—" : claims[i].measured)
        << " | " << claims[i].verdict << " |\n";
  }
  return out.str();
}

// ---------------------------------------------------------------- the pipeline

namespace {

// Why the checkpoint in a run folder is not the work of `engine` ("" when it is, or when
// there is none): the engines its manifest says trained it (the trainer's history; an
// older manifest names only the engine of its training options).
std::string ForeignEngine(const fs::path& run_dir, const std::string& engine) {
  const fs::path checkpoint = run_dir / "checkpoint";
  if (!fs::exists(checkpoint / "manifest.json")) return "";
  models::CheckpointManifest manifest;
  try {
    manifest = models::ReadManifest(checkpoint);
  } catch (const std::exception&) {
    return "";  // the trainer says what is wrong with it
  }
  json engines = manifest.resume.value("engines", json::array());
  if (!engines.is_array() || engines.empty()) {
    const std::string recorded =
        manifest.training.is_object() ? manifest.training.value("engine", std::string("libtorch")) : "libtorch";
    engines = json::array({{{"engine", recorded}, {"from_step", 0}}});
  }
  for (const auto& e : engines) {
    const std::string used = e.is_object() ? e.value("engine", std::string()) : std::string();
    if (used != engine) {
      return fmt::format("its checkpoint ({}) was trained by the {} engine (from step {}), but this stage trains "
                         "with the {} engine",
                         (checkpoint / "manifest.json").string(), used.empty() ? "unknown" : used,
                         e.is_object() ? e.value("from_step", 0L) : 0L, engine);
    }
  }
  return "";
}

std::string ModelDirName(const std::string& kind, std::uint64_t seed) { return kind + "-seed" + std::to_string(seed); }

std::string Label(const std::string& kind) {
  if (kind == "fe") return "FE";
  if (kind == "node") return "NODE";
  return kind;
}

// Relative path for links in report.md (which lives in `root`).
std::string Rel(const fs::path& p, const fs::path& root) { return fs::relative(p, root).generic_string(); }

json SummaryToJson(const OneStepSummary& summary) {
  json scenes = json::array();
  for (std::size_t s = 0; s < summary.scenes.size(); ++s) {
    json entry = {{"scene", summary.scenes[s]}, {"role", summary.roles[s]}};
    for (std::size_t l = 0; l < summary.labels.size(); ++l) {
      entry["median"][summary.labels[l]] = summary.median[s][l];
      entry["min"][summary.labels[l]] = summary.min[s][l];
      entry["max"][summary.labels[l]] = summary.max[s][l];
    }
    scenes.push_back(entry);
  }
  return json{{"labels", summary.labels}, {"runs", summary.runs}, {"scenes", scenes}};
}

std::string FormatEvalMarkdown(const json& eval) {
  std::ostringstream out;
  const auto labels = eval.value("labels", std::vector<std::string>());
  out << "| scene | role |";
  for (const auto& l : labels) out << " " << l << " median [min, max] |";
  out << "\n|---|---|";
  for (std::size_t i = 0; i < labels.size(); ++i) out << "---|";
  out << "\n";
  for (const auto& s : eval.value("scenes", json::array())) {
    out << "| " << s.value("scene", std::string()) << " | " << s.value("role", std::string()) << " |";
    for (const auto& l : labels) {
      out << " " << Sci(JsonNumber(s["median"][l])) << " [" << Sci(JsonNumber(s["min"][l])) << ", "
          << Sci(JsonNumber(s["max"][l])) << "] |";
    }
    out << "\n";
  }
  return out.str();
}

// "Never trained on: scene5 (interpolation), scene1 (extrapolation)." from the eval
// stage's roles, so the report names the scenes the data really holds.
std::string NeverTrainedSentence(const json& eval) {
  std::vector<std::string> parts;
  for (const auto& s : eval.value("scenes", json::array())) {
    const std::string role = s.value("role", std::string());
    if (role == "in_distribution" || role == "other") continue;
    parts.push_back(s.value("scene", std::string()) + (role == "heldout" ? "" : " (" + role + ")"));
  }
  if (!eval.is_object() || !eval.contains("scenes")) return "";
  if (parts.empty()) return "Every evaluated scene was trained on: nothing is held out.";
  return fmt::format("Held out, never trained on: {}.", fmt::join(parts, ", "));
}

void Section(std::ostream& out, const std::string& title) { out << "\n## " << title << "\n\n"; }

void Figure(std::ostream& out, const fs::path& png, const fs::path& root, const std::string& caption) {
  if (fs::exists(png)) {
    out << "![" << caption << "](" << Rel(png, root) << ")\n\n*" << caption << "*\n\n";
  } else {
    out << "*(figure missing: " << Rel(png, root) << " — gnuplot failed; see the stage's .gp script)*\n\n";
  }
}

// The per-trial data file `name` in the first of a run's folders (one per block of trials)
// that has it (the first folder's path when none has).
fs::path TrialPlotData(const std::vector<fs::path>& dirs, const std::string& name) {
  for (const auto& dir : dirs) {
    if (fs::exists(dir / "plots" / name)) return dir / "plots" / name;
  }
  return dirs.empty() ? fs::path(name) : dirs.front() / "plots" / name;
}

// The closed-loop paths of two runs on the same seeded forests, one panel per trial. It
// reads the per-trial data files RunNavigation writes (plots/trial_XX.dat: index 0 trees,
// 1 waypoints, 4 path, 5 collisions).
bool PlotPathComparison(const std::vector<std::pair<std::string, std::vector<fs::path>>>& runs, int trials, const fs::path& png,
                        std::string* error) {
  const int panels = std::min(trials, 4);
  if (panels <= 0 || runs.empty()) {
    if (error) *error = "nothing to plot";
    return false;
  }
  static const char* kColours[] = {"#1565c0", "#d84315", "#6a1b9a", "#2e7d32"};
  std::ostringstream gp;
  gp << "set terminal pngcairo size 1600," << (panels > 2 ? 1000 : 560) << " font 'Sans,11'\n"
     << "set output " << GnuplotQuote(png) << "\n"
     << "set multiplot layout " << (panels > 2 ? 2 : 1) << "," << std::min(panels, 2)
     << " title 'Closed loop on ice (scene1) in seeded forests: the same forests for every model' font 'Sans,14'\n"
     << "set size ratio -1\nset xrange [-4:52]\nset yrange [-14:14]\nset xlabel 'x [m]'\nset ylabel 'y [m]'\n"
     << "set key top left opaque box font 'Sans,9'\nset grid lc rgb '#dddddd'\n";
  for (int t = 0; t < panels; ++t) {
    const std::string name = fmt::format("trial_{:02d}.dat", t);
    const fs::path first = TrialPlotData(runs.front().second, name);
    gp << "set title 'trial " << t << "' noenhanced\n";
    gp << "plot " << GnuplotQuote(first) << " index 0 using 1:2:3 with circles fs solid 1.0 lc rgb '#81c784' notitle, \\\n"
       << "     " << GnuplotQuote(first) << " index 1 using 1:2:3 with circles lw 2 lc rgb '#7b1fa2' title 'waypoints'";
    for (std::size_t r = 0; r < runs.size(); ++r) {
      const fs::path dat = TrialPlotData(runs[r].second, name);
      if (!fs::exists(dat)) continue;
      const char* colour = kColours[r % 4];
      gp << ", \\\n     " << GnuplotQuote(dat) << " index 4 using 1:2 with lines lw 2.5 lc rgb '" << colour << "' title '"
         << runs[r].first << "' noenhanced"
         << ", \\\n     " << GnuplotQuote(dat) << " index 5 using 1:2 with points pt 2 ps 2.5 lw 3 lc rgb '" << colour
         << "' title '" << runs[r].first << " collisions' noenhanced";
    }
    gp << "\n";
  }
  gp << "unset multiplot\n";
  fs::path script = png;
  script.replace_extension(".gp");
  return WriteAndRenderGnuplot(script, gp.str(), error);
}

// The stages of RunReproduce, in order, sharing what the later ones need from the
// earlier ones (data paths, model folders, configuration hashes, results).
// A TrialResult as the navigate-<model> job records it, and back (the comparison reads them).
json TrialToJson(const TrialResult& t) {
  return json{{"trial", t.trial},
              {"seed", t.seed},
              {"waypoints_reached", t.waypoints_reached},
              {"num_waypoints", t.num_waypoints},
              {"collisions", t.collisions},
              {"completed", t.completed},
              {"time_s", t.time_s},
              {"path_length_m", t.path_length_m},
              {"peak_lateral_mps", t.peak_lateral_mps},
              {"peak_slip_angle_rad", t.peak_slip_angle_rad},
              {"safe_stops", t.safe_stops},
              {"recoveries", t.recoveries},
              {"recovery_time_s", t.recovery_time_s},
              {"mean_step_ms", t.mean_step_ms},
              {"max_step_ms", t.max_step_ms},
              {"mean_ess", t.mean_ess},
              {"end_reason", t.end_reason},
              {"plot", t.plot.string()}};
}

TrialResult TrialFromJson(const json& j) {
  TrialResult t;
  t.trial = j.at("trial").get<int>();
  t.seed = j.at("seed").get<std::uint64_t>();
  t.waypoints_reached = j.at("waypoints_reached").get<int>();
  t.num_waypoints = j.at("num_waypoints").get<int>();
  t.collisions = j.at("collisions").get<int>();
  t.completed = j.at("completed").get<bool>();
  t.time_s = j.at("time_s").get<double>();
  t.path_length_m = j.at("path_length_m").get<double>();
  t.peak_lateral_mps = j.at("peak_lateral_mps").get<double>();
  t.peak_slip_angle_rad = j.at("peak_slip_angle_rad").get<double>();
  t.safe_stops = j.at("safe_stops").get<int>();
  t.recoveries = j.at("recoveries").get<int>();
  t.recovery_time_s = j.at("recovery_time_s").get<double>();
  t.mean_step_ms = j.at("mean_step_ms").get<double>();
  t.max_step_ms = j.at("max_step_ms").get<double>();
  t.mean_ess = j.at("mean_ess").get<double>();
  t.end_reason = j.at("end_reason").get<std::string>();
  t.plot = j.at("plot").get<std::string>();
  return t;
}

// One job of the graph: a stage (or one run of a stage) that one terrafe invocation runs.
struct PipelineJob {
  std::string id, kind;
  std::vector<std::string> needs;
  json config;                     // its configuration: the record's hash
  fs::path stage_dir;              // moved aside when the configuration changed (empty: none)
  std::vector<fs::path> outputs;   // must exist for "done"
  std::function<json()> body;
  bool always = false;             // rerun every time (the report)
  fs::path folder{};               // where it writes, when not stage_dir (GraphJob::folder)
  StageContent content{};          // what it reads and writes: hashed into its record, checked on reuse
};

// The stages of RunReproduce as a graph of jobs, sharing what every job needs to know
// (data paths, model folders, configuration hashes); each job's results are its record.
struct ReproducePipeline {
  ReproducePipeline(const ReproduceRequest& r, int job_threads)
      : request(r),
        config(r.config),
        root(r.out),
        own_logs(!r.data.empty()),
        logs_dir(root / "logs"),
        models_dir(root / "models"),
        eval_dir(root / "eval"),
        adapt_dir(root / "adapt"),
        kstep_dir(root / "kstep"),
        compare_dir(root / "compare"),
        timelapse_png(root / "timelapse" / "timelapse.png"),
        nav_dir(root / "navigate"),
        threads(job_threads > 0 ? job_threads : r.config.threads),
        train_scenes(r.config.train_scenes.empty() ? PaperTrainScenes() : r.config.train_scenes) {
    std::string why;
    if (!config.IsValid(&why)) throw OptionsError("reproduce: " + why);
    BuildJobs();
  }

  const PipelineJob& Job(const std::string& id) const {
    for (const auto& job : jobs) {
      if (job.id == id) return job;
    }
    std::string known;
    for (const auto& job : jobs) known += (known.empty() ? "" : ", ") + job.id;
    throw OptionsError("reproduce --job: no job '" + id + "' in this run's graph (jobs: " + known + ")");
  }

  bool Done(const PipelineJob& job) const {
    return !job.always && StageFinished(root, job.id, job.config, job.outputs, job.content);
  }

  StageOutcome RunJob(const PipelineJob& job) {
    std::cout << "\n== reproduce job " << job.id << "\n" << std::flush;
    StageOutcome outcome{job.id, false, {}, 0.0};
    if (job.always) {
      const auto start = std::chrono::steady_clock::now();
      StageRecord record;
      record.name = job.id;
      record.hash = ConfigHash(job.config);
      record.config = job.config;
      record.results = job.body();
      record.finished = true;
      record.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      WriteStageRecord(root, record);
      outcome.wall_s = record.wall_s;
      return outcome;
    }
    const auto rec =
        RunStage(root, job.id, job.config, job.stage_dir, job.outputs, job.body, &outcome.skipped, job.content);
    outcome.wall_s = rec.wall_s;
    if (outcome.skipped) {
      outcome.note = "done before with the same configuration (stages/" + job.id + ".json)";
      std::cout << "   skipped: " << outcome.note << "\n";
    }
    return outcome;
  }

  // The logs, read and preprocessed once, when a job first needs them.
  const LoadedRuns& Runs() {
    if (!loaded) {
      data::PreprocessOptions preprocess;
      preprocess.initial_scene = config.initial_scene;
      loaded = LoadRuns(ExpandRunDirs(data_paths), preprocess);
    }
    return *loaded;
  }

  // A finished record's results (null: none); results that are not those recorded with
  // their hash (edited after its stage ran: RunStage reruns such a stage) are refused.
  json Results(const std::string& id) const {
    const auto record = ReadStageRecord(root, id);
    if (!record || !record->finished) return json();
    if (record->has_content_hashes() && Sha256Hex(record->results.dump()) != record->results_sha256) {
      throw Error(RecordPath(root, id).string() + ": its results were edited after the stage ran (SHA-256 differs "
                  "from the one recorded); rerun reproduce to run the stage again");
    }
    return record->results;
  }

  void Add(PipelineJob job) { jobs.push_back(std::move(job)); }

  void BuildJobs() {
    Collect();
    Train();
    Eval();
    Adapt();
    KStep();
    Compare();
    Timelapse();
    Navigate();
    Report();
  }

  // 1. simulated logs, one job per scene (or the user's logs: no job)
  void Collect() {
    json data_config;
    if (own_logs) {
      data_paths = request.data;
      for (const auto& d : request.data) data_config["data"].push_back(fs::absolute(d).string());
      // Only when given, so the hashes of earlier runs stay valid.
      if (!config.initial_scene.empty()) data_config["initial_scene"] = config.initial_scene;
      data_hash = ConfigHash(data_config);
      return;
    }
    data_paths = {logs_dir};
    data_config = {{"minutes_per_scene", config.minutes_per_scene}, {"seed", config.collect_seed}, {"scenes", "all"}};
    // A terrain file adds its terrains (and its parameters decide a rerun).
    std::vector<std::string> scenes = {"all"};
    if (!config.terrain_file.empty()) {
      const auto library = TerrainsWithFile(config.terrain_file);
      json terrains = json::object();
      for (const auto& name : TerrainFileNames(config.terrain_file)) {
        terrains[name] = TerrainParamsToJson(library.Get(name));
        const auto& paper = sim::PaperSceneNames();
        if (std::find(paper.begin(), paper.end(), name) == paper.end()) scenes.push_back(name);
      }
      data_config["terrains"] = terrains;
    }
    data_hash = ConfigHash(data_config);
    CollectRequest all;
    all.scenes = scenes;
    all.base.terrain_config = config.terrain_file;
    std::vector<std::string> collect_ids;
    // One scene's log depends on the request seed and its name only (SceneSeed): the same
    // whether the scenes are collected together or one per job.
    for (const auto& scene : ResolveCollectScenes(all)) {
      json scene_config = {{"minutes_per_scene", config.minutes_per_scene}, {"seed", config.collect_seed}, {"scene", scene}};
      if (data_config.contains("terrains")) scene_config["terrains"] = data_config["terrains"];
      const fs::path dir = logs_dir / scene;
      const std::string id = "collect-" + scene;
      collect_ids.push_back(id);
      Add({id, "collect", {}, scene_config, {}, {dir / data::kOdomFileName}, [this, scene, dir] {
             CollectRequest collect;
             collect.scenes = {scene};
             collect.base.terrain_config = config.terrain_file;
             collect.minutes = config.minutes_per_scene;
             collect.seed = config.collect_seed;
             collect.out = dir;
             collect.show_progress = request.show_progress;
             json written = json::array();
             for (const auto& d : CollectScenes(collect)) written.push_back(d.string());
             return json{{"runs", written}};
           }});
      // Moved out of logs/ when its files changed: inside, it would be read as one more run.
      jobs.back().content.outputs = {dir};
      jobs.back().content.own_folder = dir;
      jobs.back().content.aside_prefix = root / "logs.stale" / (scene + ".stale-");
    }
    // The collect stage: every scene's record, gathered.
    Add({"collect", "gather", collect_ids, data_config, {}, {logs_dir}, [this, collect_ids] {
           json written = json::array();
           for (const auto& id : collect_ids) {
             for (const auto& run : Results(id).value("runs", json::array())) written.push_back(run);
           }
           return json{{"runs", written}};
         }});
    jobs.back().content.input_records = collect_ids;
  }

  // 2. FE and NODE, one job per model × seed
  void Train() {
    json train_config = {{"data", data_hash}, {"train_scenes", train_scenes}, {"runs", json::object()}};
    std::vector<std::string> train_ids;
    std::vector<fs::path> manifests;
    const std::vector<std::string> needs = own_logs ? std::vector<std::string>{} : std::vector<std::string>{"collect"};
    for (const std::string kind : {"fe", "node"}) {
      for (const auto seed : config.seeds) {
        auto options = PresetTrainerOptions(kind, config.trainer_preset);
        options.steps = config.train_steps;
        options.eval_every = std::min(config.eval_every, config.train_steps);
        options.checkpoint_every = std::max(options.eval_every, std::min(options.checkpoint_every, config.train_steps));
        options.eval_examples = config.eval_examples;
        options.seed = seed;
        options.num_threads = config.threads;  // what the hash sees; the job runs with its own count
        if (!config.train_engine.empty()) options.engine = train::ParseTrainEngine(config.train_engine);
        const std::string name = ModelDirName(kind, seed);
        train_config["runs"][name] = options;
        model_dirs.push_back(models_dir / name);
        model_labels.push_back(Label(kind));
        const fs::path dir = models_dir / name;
        manifests.push_back(dir / "checkpoint" / "manifest.json");
        const json run_config = {{"data", data_hash}, {"train_scenes", train_scenes}, {"options", options}};
        train_ids.push_back("train-" + name);
        const std::string engine = train::ToString(options.engine);
        auto foreign_engine = [dir, engine] { return ForeignEngine(dir, engine); };
        Add({train_ids.back(), "train", needs, run_config, dir, {manifests.back()},
             [this, options, dir, name, foreign_engine] {
               std::cout << "-- train " << name << "\n";
               // A checkpoint here that another engine trained (a `terrafe train` into this folder)
               // is not this stage's to resume: moved aside, trained afresh.
               if (const std::string why = foreign_engine(); !why.empty()) {
                 const fs::path aside = MoveAside(dir, dir.string() + ".stale-engine");
                 std::cerr << "reproduce: " << name << ": " << why << "; moved to " << aside.string()
                           << " and training from step 0\n";
               }
               TrainRunRequest run;
               run.options = options;
               run.options.num_threads = threads;
               run.train_scenes = train_scenes;
               for (const auto& p : data_paths) run.run_paths.push_back(p.string());
               run.out = dir;
               run.show_progress = request.show_progress;
               const auto summary = TrainOnRuns(run, Runs().sets);
               std::cout << summary.BriefReport() << "\n";
               return json{{"steps", summary.steps_done},
                           {"wall_s", summary.wall_seconds},
                           {"steps_per_s", summary.steps_per_second},
                           {"final_train_loss", summary.final_train_loss}};
             }});
        jobs.back().content.log_inputs = data_paths;
        jobs.back().content.input_records = needs;
        jobs.back().content.verify = foreign_engine;
      }
    }
    train_hash = ConfigHash(train_config);
    Add({"train", "gather", train_ids, train_config, {}, manifests, [this, train_ids] {
           json results = json::object();
           for (const auto& id : train_ids) results[id.substr(6)] = Results(id);
           return results;
         }});
    jobs.back().content.input_records = train_ids;
  }

  // 3. one-step MSE per scene, training curves, error per scene
  void Eval() {
    json stage_config = {{"train", train_hash}, {"examples", config.eval_examples}, {"seed", 0}};
    if (!config.heldout_scenes.empty()) stage_config["heldout"] = config.heldout_scenes;
    Add({"eval", "eval", {"train"}, stage_config, eval_dir, {eval_dir / "one_step.csv"}, [this] {
           train::OneStepOptions options;
           options.num_examples = config.eval_examples;
           options.seed = 0;
           const auto table = EvaluateCheckpoints(model_dirs, model_labels, Runs().sets, options, config.heldout_scenes);
           std::cout << "one-step MSE (raw units, mean over the 6 increment components)\n" << FormatOneStepTable(table);
           WriteOneStepCsv(eval_dir / "one_step.csv", table);
           const auto summary = SummarizeByLabel(table);
           WriteOneStepSummaryCsv(eval_dir / "one_step.summary.csv", summary);
           try {
             PlotErrorPerScene(summary, eval_dir / "error_per_scene.png");
           } catch (const std::exception& e) {
             std::cerr << "warning: " << e.what() << "\n";
           }
           try {
             PlotTrainingCurves(model_dirs, model_labels, eval_dir / "training_curves.png");
           } catch (const std::exception& e) {
             std::cerr << "warning: " << e.what() << "\n";
           }
           return SummaryToJson(summary);
         }});
    jobs.back().content.inputs = model_dirs;
    jobs.back().content.log_inputs = data_paths;
    jobs.back().content.input_records = {"train"};
  }

  // 4. MSE against the number of online points
  void Adapt() {
    const fs::path fe_dir = models_dir / ModelDirName("fe", config.seeds.front());
    const fs::path node_dir = models_dir / ModelDirName("node", config.seeds.front());
    const json stage_config = {{"train", train_hash},
                               {"fe", fe_dir.filename().string()},
                               {"node", node_dir.filename().string()},
                               {"windows", config.adapt_windows},
                               {"max_queries", config.adapt_max_queries}};
    Add({"adapt", "adapt", {"train"}, stage_config, adapt_dir, {adapt_dir / "adapt_curve.csv"}, [this, fe_dir, node_dir] {
           AdaptCurveOptions options;
           options.window_sizes = config.adapt_windows;
           options.max_queries_per_scene = config.adapt_max_queries;
           if (!config.train_scenes.empty()) options.prior_scenes = config.train_scenes;
           const auto result = RunAdaptCurveCommand(fe_dir, node_dir, Runs().sets, data_paths, adapt_dir, options);
           json first = json::object(), table = json::array();
           std::vector<int> windows = config.adapt_windows;
           std::sort(windows.begin(), windows.end());
           std::map<std::string, bool> scenes;
           for (const auto& row : result.rows) {
             scenes[row.scene] = true;
             table.push_back(
                 {{"scene", row.scene}, {"role", row.role}, {"method", row.method}, {"n", row.n}, {"mse", row.mse}});
           }
           for (const auto& [scene, unused] : scenes) {
             if (std::find(config.kstep_scenes.begin(), config.kstep_scenes.end(), scene) == config.kstep_scenes.end())
               continue;
             for (const std::string method : {"fe-window", "fe-window-prior", "fe-rls"}) {
               json value;  // null: never
               for (int n : windows) {
                 const double m = result.Mse(scene, method, n), b = result.Mse(scene, "node", n);
                 if (std::isfinite(m) && std::isfinite(b) && m < b) {
                   value = n;
                   break;
                 }
               }
               first[scene][method] = value;
             }
           }
           // The report shows the held-out scenes; the CSV and the figure have every scene.
           AdaptCurveResult held_out = result;
           held_out.rows.clear();
           for (const auto& row : result.rows) {
             if (row.role != "in_distribution") held_out.rows.push_back(row);
           }
           return json{{"first_n_beating_node", first}, {"rows", table}, {"text", FormatAdaptCurveTable(held_out)}};
         }});
    jobs.back().content.inputs = {fe_dir, node_dir};
    jobs.back().content.log_inputs = data_paths;
    jobs.back().content.input_records = {"train"};
  }

  // 5. accumulated k-step error
  void KStep() {
    KStepOptions options;
    options.scenes = config.kstep_scenes;
    options.horizon_steps = config.kstep_horizon_steps;
    options.rollouts_per_model = config.kstep_rollouts;
    options.example_transitions = config.eval_examples;
    options.seed = 0;
    const json stage_config = {{"train", train_hash},
                               {"scenes", options.scenes},
                               {"horizon_steps", options.horizon_steps},
                               {"rollouts_per_model", options.rollouts_per_model},
                               {"example_transitions", options.example_transitions},
                               {"protocols", {"elsewhere", "preceding"}},
                               {"seed", options.seed}};
    Add({"kstep", "kstep", {"train"}, stage_config, kstep_dir, {kstep_dir / "kstep.csv"}, [this, options] {
           auto finals = [](const KStepResult& result) {
             json values = json::object();
             for (const auto& curve : result.curves) {
               if (!curve.median.empty()) values[curve.scene][curve.label] = curve.median.back();
             }
             return values;
           };
           KStepOptions random_examples = options;
           random_examples.examples = KStepExamples::kElsewhere;
           const auto primary =
               RunKStepCommand(model_dirs, model_labels, Runs().sets, data_paths, kstep_dir, random_examples);
           KStepOptions preceding = options;
           preceding.examples = KStepExamples::kPreceding;
           const auto online =
               RunKStepCommand(model_dirs, model_labels, Runs().sets, data_paths, kstep_dir / "preceding", preceding);
           return json{{"final", finals(primary)},
                       {"final_preceding", finals(online)},
                       {"examples", options.example_transitions},
                       {"horizon_s", primary.nominal_dt * options.horizon_steps},
                       {"text", FormatKStepTable(primary)},
                       {"text_preceding", FormatKStepTable(online)}};
         }});
    jobs.back().content.inputs = model_dirs;
    jobs.back().content.log_inputs = data_paths;
    jobs.back().content.input_records = {"train"};
  }

  // 5b. every online-adaptation method streamed predict-before-update (`terrafe compare`)
  // over the held-out scenes and, on the simulator, a pavement -> ice crossing
  std::vector<std::string> CompareMethods() const {
    if (!config.compare_methods.empty()) return config.compare_methods;
    // compare's default set (opt-in methods such as fe-rollout only through compare_methods)
    // less those that need models reproduce does not train.
    std::vector<std::string> methods;
    for (const auto& m : DefaultCompareMethods()) {
      const std::string needs = CompareMethodNeeds(m);
      if (needs.empty() || needs == "fe" || needs == "node") methods.push_back(m);
    }
    return methods;
  }

  void Compare() {
    const auto methods = CompareMethods();
    const bool cross = !own_logs && config.compare_cross_minutes > 0.0;
    json stage_config = {{"train", train_hash},
                         {"data", data_hash},
                         {"methods", methods},
                         {"streams", config.kstep_scenes},
                         {"prior_scenes", train_scenes},
                         {"options", CompareOptionsJson(CompareOptions{})}};
    if (cross) {
      stage_config["cross"] = {{"scene", "scene0"}, {"cross", "scene1"}, {"minutes", config.compare_cross_minutes},
                               {"seed", config.collect_seed + 1}};
    }
    Add({"compare", "compare", {"train"}, stage_config, compare_dir, {compare_dir / "compare.md"}, [this, methods, cross] {
           CompareCommand command;
           command.options.methods = methods;
           command.out_dir = compare_dir;
           command.prior_scenes = train_scenes;
           for (const auto seed : config.seeds) {
             command.fe.push_back(models_dir / ModelDirName("fe", seed));
             command.node.push_back(models_dir / ModelDirName("node", seed));
           }
           const auto& heldout = config.kstep_scenes;
           auto is_heldout = [&](const std::string& scene) {
             return std::find(heldout.begin(), heldout.end(), scene) != heldout.end();
           };
           if (own_logs) {
             command.prior_data = data_paths;
             command.initial_scene = config.initial_scene;
             // The runs holding a held-out scene (all runs when none is named by its folder).
             for (const auto& dir : ExpandRunDirs(data_paths)) {
               for (const auto& set : Runs().sets) {
                 if (set.source == dir.filename().string() && is_heldout(set.scene)) {
                   command.data.push_back(dir);
                   break;
                 }
               }
             }
             if (command.data.empty()) command.data = data_paths;
           } else {
             command.prior_data = {logs_dir};
             for (const auto& scene : heldout) {
               if (fs::exists(logs_dir / scene)) command.data.push_back(logs_dir / scene);
             }
             if (cross) {
               CollectRequest collect;
               collect.scenes = {"scene0"};
               collect.cross_scene = "scene1";
               collect.minutes = config.compare_cross_minutes;
               collect.seed = config.collect_seed + 1;
               collect.base.terrain_config = config.terrain_file;
               collect.out = compare_dir / "pavement-ice-crossing";
               collect.show_progress = false;
               CollectScenes(collect);
               command.data.push_back(collect.out);
             }
           }
           if (command.data.empty()) throw Error("reproduce compare: no held-out scene among the logs");
           const CompareResult result = RunCompareCommand(command);
           // Per stream and method: the median over seeds of the one-step MSE and the 10 s error.
           json summary = json::object();
           for (const auto& row : result.rows) {
             auto& entry = summary[row.stream][row.method];
             entry["one_step_mse"].push_back(row.one_step_mse);
             if (!row.position_m.empty()) entry["position_m_last"].push_back(row.position_m.back());
           }
           // The tables (compare/compare.md) carry the update µs of this machine: the record
           // keeps only what a rerun reproduces exactly.
           return json{{"streams", result.streams},
                       {"methods", methods},
                       {"horizons_s", result.options.horizons_s},
                       {"per_seed", summary}};
         }});
    jobs.back().content.inputs = model_dirs;
    jobs.back().content.log_inputs = data_paths;
    jobs.back().content.input_records = {"train"};
  }

  // 6. predicted rollouts during a fast turn
  void Timelapse() {
    TimelapseOptions options;
    options.scene = config.timelapse_scene;
    // On the simulator the turn is a scripted one at 4.5 m/s (random driving seldom turns
    // hard at speed); on the user's logs, the fastest turn of their scene.
    const std::string source = own_logs ? "logs" : "scripted fast turn";
    const json stage_config = {{"train", train_hash}, {"scene", options.scene}, {"source", source}};
    Add({"timelapse", "timelapse", {"train"}, stage_config, timelapse_png.parent_path(), {timelapse_png}, [this, options] {
           std::vector<fs::path> dirs = {models_dir / ModelDirName("fe", config.seeds.front()),
                                         models_dir / ModelDirName("node", config.seeds.front())};
           std::vector<data::TransitionSet> scripted;
           if (!own_logs) {
             const auto log = SimulateFastTurnLog(options.scene);
             data::WriteDrivingLog(timelapse_png.parent_path() / "fast_turn_log", log);
             data::PreprocessOptions preprocess;
             preprocess.scene = options.scene;
             scripted = data::BuildTransitionSets(log, preprocess);
           }
           const auto& sets = own_logs ? Runs().sets : scripted;
           std::string error;
           if (!PlotRolloutTimelapse(dirs, {"FE", "NODE"}, sets, options, timelapse_png, &error)) {
             throw Error("timelapse: " + error);
           }
           return json::object();
         }});
    jobs.back().content.inputs = {models_dir / ModelDirName("fe", config.seeds.front()),
                                  models_dir / ModelDirName("node", config.seeds.front())};
    if (own_logs) jobs.back().content.log_inputs = data_paths;
    jobs.back().content.input_records = {"train"};
  }

  // The options of one model's closed-loop run (trials first .. first + count - 1).
  NavigationOptions NavOptions(const std::string& kind, const std::string& precision, int first, int count) const {
    NavigationOptions options;
    options.world = "forest";
    options.terrain = "scene1";
    options.terrain_file = config.terrain_file;
    options.trials = count;
    options.first_trial = first;
    options.seed = config.nav_seed;
    options.mppi.num_samples = config.nav_samples;
    options.mppi.horizon = config.nav_horizon;
    options.oracle_samples = config.nav_oracle_samples;
    options.max_time_s = config.nav_max_time_s;
    options.precision = control::ParsePrecision(precision);
    if (threads > 0) options.num_threads = threads;
    options.prior_logs = logs_dir;
    if (kind == "fe" || kind == "node") {
      options.model = (models_dir / ModelDirName(kind, config.seeds.front())).string();
    } else {
      options.model = kind;
    }
    options.label = Label(kind);
    return options;
  }

  // One job's share of a model's closed-loop trials.
  struct NavBlock {
    std::string id;
    int first = 0, count = 0;
    fs::path dir;
  };
  // A model's trials as jobs: one job (navigate-<label>, the layout of runs before blocks
  // existed, so their records stay valid) or blocks of nav_trials_per_job trials.
  std::vector<NavBlock> NavBlocks(const std::string& label) const {
    const int n = config.nav_trials_per_job;
    if (n <= 0 || n >= config.nav_trials) return {{"navigate-" + label, 0, config.nav_trials, nav_dir / label}};
    std::vector<NavBlock> blocks;
    for (int first = 0; first < config.nav_trials; first += n) {
      const int count = std::min(n, config.nav_trials - first);
      const std::string range = fmt::format("trials{:02d}-{:02d}", first, first + count - 1);
      blocks.push_back({"navigate-" + label + "-" + range, first, count, nav_dir / label / range});
    }
    return blocks;
  }

  // 7. closed loop on ice (simulator only): one job per model (or per block of its trials),
  // then the comparison
  void Navigate() {
    if (own_logs || config.nav_trials == 0) return;
    // bf16 where the CPU has bf16 instructions (AMX or avx512_bf16: ≈ 1.8× fp32 at the paper
    // size, the same closed-loop outcomes on ice, docs/rollout_precision.md); fp32 elsewhere,
    // where oneDNN would emulate bf16 more slowly than fp32.
    const std::string precision =
        config.nav_precision == "bf16" && !control::CpuRunsBf16Natively() ? "fp32" : config.nav_precision;
    json stage_config = {{"train", train_hash},
                         {"data", data_hash},
                         {"trials", config.nav_trials},
                         {"seed", config.nav_seed},
                         {"samples", config.nav_samples},
                         {"horizon", config.nav_horizon},
                         {"oracle_samples", config.nav_oracle_samples},
                         {"models", config.nav_models},
                         {"max_time_s", config.nav_max_time_s},
                         {"precision", precision}};
    if (!config.terrain_file.empty()) stage_config["terrain_file"] = config.terrain_file;
    std::vector<std::string> nav_ids;
    for (const auto& kind : config.nav_models) {
      json model_config = stage_config;
      model_config["model"] = kind;
      const std::string label = Label(kind);
      const std::vector<std::string> needs =
          kind == "fe" || kind == "node" ? std::vector<std::string>{"train"} : std::vector<std::string>{"collect"};
      const auto blocks = NavBlocks(label);
      for (const auto& block : blocks) {
        json block_config = model_config;
        if (blocks.size() > 1) {
          block_config["first_trial"] = block.first;
          block_config["block_trials"] = block.count;
        }
        nav_ids.push_back(block.id);
        Add({block.id, "navigate", needs, block_config, block.dir, {block.dir / "trials.csv"},
             [this, kind, precision, block] {
               const NavigationOptions options = NavOptions(kind, precision, block.first, block.count);
               std::cout << "-- navigate " << options.label << ": trial(s) " << block.first << ".."
                         << block.first + block.count - 1 << "\n"
                         << std::flush;
               const NavigationRun run = RunNavigation(options, block.dir);
               json trials = json::array();
               for (const auto& t : run.trials) trials.push_back(TrialToJson(t));
               return json{{"label", run.label}, {"trials", trials}};
             }});
        if (kind == "fe" || kind == "node") {
          jobs.back().content.inputs = {models_dir / ModelDirName(kind, config.seeds.front())};
        }
        if (kind == "fe") jobs.back().content.log_inputs = {logs_dir};  // its prior's logs
        jobs.back().content.input_records = needs;
      }
    }
    // The gathered comparison is the same whichever blocks ran it (trial i keeps seed + i).
    if (config.nav_trials_per_job > 0 && config.nav_trials_per_job < config.nav_trials) {
      stage_config["trials_per_job"] = config.nav_trials_per_job;
    }
    Add({"navigate", "gather", nav_ids, stage_config, {}, {nav_dir / "comparison.md"}, [this, precision] {
           std::vector<NavigationRun> nav_runs;
           json models = json::object();
           std::vector<std::pair<std::string, std::vector<fs::path>>> paths;
           for (const auto& kind : config.nav_models) {
             NavigationRun run;
             run.options = NavOptions(kind, precision, 0, config.nav_trials);
             std::vector<fs::path> dirs;
             for (const auto& block : NavBlocks(Label(kind))) {
               const json recorded = Results(block.id);
               if (recorded.is_null()) throw Error("reproduce navigate: job " + block.id + " has no finished record");
               run.label = recorded.at("label").get<std::string>();
               for (const auto& t : recorded.at("trials")) run.trials.push_back(TrialFromJson(t));
               dirs.push_back(block.dir);
             }
             int collisions = 0, collision_free = 0, completed = 0, waypoints = 0, total_waypoints = 0;
             int safe_stops = 0, never_moved = 0;
             double time_sum = 0.0;
             for (const auto& t : run.trials) {
               collisions += t.collisions;
               collision_free += CollisionFree(t) ? 1 : 0;
               completed += t.completed ? 1 : 0;
               safe_stops += t.safe_stops;
               never_moved += NeverMoved(t) ? 1 : 0;
               waypoints += t.waypoints_reached;
               total_waypoints += t.num_waypoints;
               time_sum += t.time_s;
             }
             models[run.label] = {{"trials", static_cast<int>(run.trials.size())},
                                  {"collisions", collisions},
                                  {"collision_free", collision_free},
                                  {"completed", completed},
                                  {"time_outs", static_cast<int>(run.trials.size()) - completed},
                                  {"safe_stops", safe_stops},
                                  {"never_moved", never_moved},
                                  {"waypoints", waypoints},
                                  {"total_waypoints", total_waypoints},
                                  {"mean_time_s", run.trials.empty() ? 0.0 : time_sum / run.trials.size()}};
             if (kind == "fe" || kind == "node") paths.emplace_back(run.label, dirs);
             nav_runs.push_back(std::move(run));
           }
           WriteNavigationComparison(nav_dir / "comparison.md", nav_runs);
           std::cout << FormatNavigationSummary(nav_runs);
           std::string error;
           if (!PlotPathComparison(paths, config.nav_trials, nav_dir / "paths_fe_vs_node.png", &error)) {
             std::cerr << "warning: " << error << "\n";
           }
           return json{{"models", models}, {"table", FormatNavigationSummary(nav_runs)}, {"precision", precision}};
         }});
    // Its folder holds the blocks' folders, so it has no stage_dir to move aside.
    jobs.back().folder = nav_dir;
    jobs.back().content.input_records = nav_ids;
    jobs.back().content.outputs = {nav_dir / "comparison.md", nav_dir / "paths_fe_vs_node.png",
                                   nav_dir / "paths_fe_vs_node.gp"};
  }

  // 8. claims + report (always rewritten: cheap, and it reflects every job's record)
  void Report() {
    std::vector<std::string> needs;
    for (const auto& job : jobs) {
      if (job.kind != "collect" && job.kind != "train" && job.kind != "navigate") needs.push_back(job.id);
    }
    Add({"report", "report", needs, json{{"train", train_hash}}, {}, {root / "report.md"}, [this] {
           WriteReport();
           return json::object();
         },
         true});
  }

  void WriteReport() {
    const json eval_results = Results("eval"), adapt_results = Results("adapt"), kstep_results = Results("kstep"),
               nav_results = Results("navigate");
    const auto claims = EvaluateClaims(eval_results, adapt_results, kstep_results, nav_results);
    std::cout << FormatClaimsTable(claims);
    std::ostringstream md;
    md << "# terrafe reproduce — preset " << config.preset << "\n\n"
       << "Generated by `"
       << (request.command_line.empty() ? "terrafe reproduce --preset " + config.preset + " --out " + root.string()
                                        : request.command_line)
       << "`" << (own_logs ? " on your logs" : " on the built-in simulator") << ". Effective configuration and seeds: "
       << "[reproduce_config.json](reproduce_config.json); each job's configuration, hash and wall time: "
       << "`stages/*.json`.\n\n"
       << "Models: FE (function encoder, k = 8 neural-ODE bases, coefficients by least squares) and NODE (one neural "
       << "ODE), trained on " << fmt::format("{}", fmt::join(train_scenes, ", ")) << " for " << config.train_steps
       << " steps (trainer preset " << config.trainer_preset
       << (config.train_engine.empty() ? std::string() : ", " + config.train_engine + " engine") << "), seeds "
       << fmt::format("{}", fmt::join(config.seeds, ", ")) << ". " << NeverTrainedSentence(eval_results) << "\n";
    Section(md, "The paper's claims, measured");
    md << FormatClaimsTable(claims);
    Section(md, "One-step error per scene");
    md << "FE coefficients from " << config.eval_examples << " example transitions of each scene; training scenes "
       << "scored on their 20 % test split. One-step MSE in raw units (mean over the 6 increment components), median "
       << "[min, max] over seeds.\n\n"
       << FormatEvalMarkdown(eval_results) << "\n";
    Figure(md, eval_dir / "error_per_scene.png", root, "One-step MSE per scene (median, min–max over seeds)");
    Figure(md, eval_dir / "training_curves.png", root,
           "Training curves: median and min–max band over seeds, in-distribution, interpolation, extrapolation");
    try {
      const std::string table = FormatHeldOutDuringTraining(model_dirs);
      md << "Held-out scenes during training: each run's lowest one-step MSE over its evaluations (every "
         << config.eval_every << " steps) against its final one. Every other table here uses the final models. "
         << "A final / lowest ratio well above 1 on a held-out scene while the training scenes keep improving "
         << "means the bases specialise to the training terrains: choose the step on a validation terrain "
         << "(`terrafe train --keep-best-on`), never on these scenes, which would tune on the test set.\n\n"
         << table << "\n";
    } catch (const std::exception& e) {
      std::cerr << "warning: " << e.what() << "\n";
    }
    Section(md, "Online adaptation: error against the number of online points");
    md << "```\n" << adapt_results.value("text", std::string("(not run)\n")) << "```\n\n";
    Figure(md, adapt_dir / "adapt_curve.png", root, "One-step MSE against the number n of online transitions");
    Section(md, "Accumulated k-step error");
    md << config.kstep_rollouts << " open-loop rollouts per model over the logged commands, from the logged state; "
       << "error = mean over (x, y, heading, vx, vy, wz) of the squared error, accumulated over the steps. FE "
       << "coefficients from " << config.eval_examples << " random transitions of the scene outside the window (as "
       << "the one-step evaluation):\n\n```\n"
       << kstep_results.value("text", std::string("(not run)\n")) << "```\n\n";
    Figure(md, kstep_dir / "kstep.png", root, "Accumulated k-step MSE over the horizon: median and 10–90 % band");
    md << "The same windows with the FE coefficients fitted on the " << config.eval_examples
       << " transitions just before each window (what the robot has online):\n\n```\n"
       << kstep_results.value("text_preceding", std::string("(not run)\n")) << "```\n\n";
    Figure(md, kstep_dir / "preceding" / "kstep.png", root,
           "Accumulated k-step MSE, FE coefficients from the preceding transitions");
    Section(md, "Online adaptation methods, streamed");
    const json compare_results = Results("compare");
    const fs::path compare_md = compare_dir / "compare.md";
    if (compare_results.is_object() && fs::exists(compare_md)) {
      std::string tables = ReadFile(compare_md);
      if (tables.rfind("# terrafe compare\n\n", 0) == 0) tables.erase(0, std::string("# terrafe compare\n\n").size());
      md << "`terrafe compare` over the held-out scenes"
         << (own_logs || config.compare_cross_minutes <= 0.0
                 ? std::string()
                 : fmt::format(" and a {:g}-minute pavement (scene0) → ice (scene1) crossing", config.compare_cross_minutes))
         << ": every method predicts each transition before it updates on it; the FE methods use the bases of every "
         << "training seed. Protocol, CSVs and figures: [compare/compare.md](compare/compare.md).\n\n"
         << tables << "\n";
      Figure(md, compare_dir / "compare-bars.png", root, "One-step MSE per stream and method (median, min–max over seeds)");
    } else {
      md << "Not run.\n\n";
    }
    Section(md, "Predicted rollouts during a fast turn on ice");
    Figure(md, timelapse_png, root, "Timelapse of FE and NODE rollouts predicted from the logged state and commands");
    Section(md, "Closed loop on ice in a forest");
    if (nav_results.is_object() && nav_results.contains("table")) {
      md << "MPPI at 10 Hz, K = " << config.nav_samples << ", T = " << config.nav_horizon
         << " (oracle K = " << config.nav_oracle_samples << "), " << nav_results.value("precision", std::string())
         << " rollouts, " << config.nav_trials << " seeded forests (seeds " << config.nav_seed << "…"
         << config.nav_seed + config.nav_trials - 1 << "); FE coefficients adapted online from the robot's odometry. "
         << "Per-trial figures and tables: [navigate/comparison.md](navigate/comparison.md).\n\n"
         << nav_results.value("table", std::string()) << "\n";
      Figure(md, nav_dir / "paths_fe_vs_node.png", root, "Closed-loop paths, FE vs NODE, on the same forests");
    } else {
      md << "Not run" << (own_logs ? " (your logs: the closed loop needs the simulator)" : "") << ".\n";
    }
    Section(md, "Jobs");
    md << "| job | kind | wall time when it ran |\n|---|---|---|\n";
    for (const auto& job : jobs) {
      if (job.always) continue;
      const auto record = ReadStageRecord(root, job.id);
      md << "| " << job.id << " | " << job.kind << " | "
         << (record && record->finished ? FormatDuration(record->wall_s) : std::string("not run")) << " |\n";
    }
    WriteFileAtomically(root / "report.md", md.str());
    std::cout << "wrote " << (root / "report.md").string() << "\n";
  }

  const ReproduceRequest& request;
  const ReproduceConfig& config;
  const fs::path root;
  const bool own_logs;
  const fs::path logs_dir, models_dir, eval_dir, adapt_dir, kstep_dir, compare_dir, timelapse_png, nav_dir;
  const int threads;
  const std::vector<std::string> train_scenes;
  std::vector<PipelineJob> jobs;
  std::vector<fs::path> data_paths;
  std::optional<LoadedRuns> loaded;
  std::string data_hash, train_hash;
  std::vector<fs::path> model_dirs;
  std::vector<std::string> model_labels;
};

json RequestToJson(const ReproduceRequest& request) {
  json data = json::array();
  for (const auto& d : request.data) data.push_back(fs::absolute(d).string());
  return json{{"config", request.config}, {"data", data}, {"command_line", request.command_line}};
}

void WriteEffectiveConfig(const ReproduceRequest& request) {
  json effective = request.config;
  effective["out"] = request.out.string();
  for (const auto& d : request.data) effective["data"].push_back(d.string());
  WriteFileAtomically(request.out / "reproduce_config.json", effective.dump(2) + "\n");
}

}  // namespace

std::vector<StageOutcome> RunReproduce(const ReproduceRequest& request) {
  ReproducePipeline pipeline(request, 0);
  fs::create_directories(request.out);
  // One run per output folder: a second one would mix its stages into this one's.
  const FolderLock lock(request.out);
  WriteEffectiveConfig(request);
  std::vector<StageOutcome> outcomes;
  for (const auto& job : pipeline.jobs) outcomes.push_back(pipeline.RunJob(job));
  return outcomes;
}

JobGraph ReproduceJobGraph(const ReproduceRequest& request, const fs::path& terrafe_binary) {
  ReproducePipeline pipeline(request, 0);
  JobGraph graph;
  const fs::path out = fs::absolute(request.out);
  for (const auto& job : pipeline.jobs) {
    GraphJob g;
    g.id = job.id;
    g.kind = job.kind;
    g.needs = job.needs;
    // A job whose needs rerun may see other inputs: it runs, and skips itself (RunStage) if
    // what it finds then is what its record holds.
    g.done = pipeline.Done(job) && std::all_of(job.needs.begin(), job.needs.end(), [&](const std::string& need) {
               return std::any_of(graph.jobs.begin(), graph.jobs.end(),
                                  [&](const GraphJob& earlier) { return earlier.id == need && earlier.done; });
             });
    g.argv = {terrafe_binary.string(), "reproduce", "--out", out.string(), "--job", job.id};
    g.log = out / "jobs" / job.id / "log.txt";
    const fs::path& folder = job.folder.empty() ? job.stage_dir : job.folder;
    if (!folder.empty()) g.folder = folder.lexically_relative(request.out);
    graph.jobs.push_back(std::move(g));
  }
  return graph;
}

std::vector<StageOutcome> RunReproduceGraph(const ReproduceRequest& request, const fs::path& terrafe_binary,
                                            const ExecutorOptions& executor, ExecutorReport* report) {
  fs::create_directories(request.out);
  const JobGraph graph = ReproduceJobGraph(request, terrafe_binary);
  std::optional<FolderLock> lock;
  if (!executor.dry_run) {
    // The driver holds the folder's lock for the whole run; the jobs lock their own folders.
    lock.emplace(request.out);
    WriteEffectiveConfig(request);
    WriteFileAtomically(request.out / "jobs" / "request.json", RequestToJson(request).dump(2) + "\n");
  }
  const ExecutorReport r = RunJobGraph(graph, request.out, executor);
  if (report) *report = r;
  std::vector<StageOutcome> outcomes;
  if (executor.dry_run) return outcomes;
  for (const auto& job : graph.jobs) {
    const auto record = ReadStageRecord(request.out, job.id);
    outcomes.push_back({job.id, job.done, job.done ? "done before with the same configuration" : "",
                        record ? record->wall_s : 0.0});
  }
  return outcomes;
}

void RunReproduceJob(const fs::path& out, const std::string& id, int threads) {
  const fs::path request_path = out / "jobs" / "request.json";
  ReproduceRequest request;
  try {
    const json j = json::parse(ReadFile(request_path));
    request.config = ReproduceConfigFromJson(j.at("config"), request_path.string());
    for (const auto& d : j.at("data")) request.data.push_back(d.get<std::string>());
    request.command_line = j.at("command_line").get<std::string>();
  } catch (const json::exception& e) {
    throw InputError(request_path.string(), 0, "", std::string("not a reproduce request (") + e.what() + ")");
  }
  request.out = out;
  // A job's output is its log file (jobs/<id>/log.txt, Slurm's output): the bars print a
  // line at every 10 % there, so a long training shows where it is and its ETA.
  request.show_progress = true;
  ReproducePipeline pipeline(request, threads);
  const PipelineJob& job = pipeline.Job(id);
  RunAsGraphJob(out, id, ConfigHash(job.config), [&] { pipeline.RunJob(job); });
}

}  // namespace terrafe::experiments
