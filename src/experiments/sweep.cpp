#include "terrafe/experiments/sweep.h"

#include <fmt/format.h>
#include <yaml-cpp/yaml.h>

#include <iostream>
#include <optional>
#include <set>
#include <sstream>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/folder_lock.h"
#include "terrafe/core/yaml.h"
#include "terrafe/experiments/datasets.h"
#include "terrafe/experiments/reproduce.h"
#include "terrafe/experiments/training.h"

namespace terrafe::experiments {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// A YAML scalar as JSON: bool, integer, number or string, as it reads.
json ScalarToJson(const YAML::Node& node) {
  const std::string text = node.Scalar();
  if (text == "true" || text == "false") return text == "true";
  try {
    std::size_t used = 0;
    const long long i = std::stoll(text, &used);
    if (used == text.size()) return i;
  } catch (const std::exception&) {
  }
  try {
    std::size_t used = 0;
    const double d = std::stod(text, &used);
    if (used == text.size()) return d;
  } catch (const std::exception&) {
  }
  return text;
}

template <typename T>
std::vector<T> List(const fs::path& file, const YAML::Node& node, const std::string& key) {
  if (!node.IsSequence() || node.size() == 0) {
    throw InputError(file.string(), node.Mark().line + 1, key, "must be a non-empty list");
  }
  try {
    return node.as<std::vector<T>>();
  } catch (const YAML::Exception&) {
    throw InputError(file.string(), node.Mark().line + 1, key, "wrong type of an element");
  }
}

// Every combination of the grid's values, the first key varying slowest.
void Combine(const std::vector<std::pair<std::string, std::vector<json>>>& grid, std::size_t index, json current,
             std::vector<json>* out) {
  if (index == grid.size()) {
    out->push_back(current);
    return;
  }
  for (const auto& value : grid[index].second) {
    current[grid[index].first] = value;
    Combine(grid, index + 1, current, out);
  }
}

std::string VariantName(std::size_t i) { return fmt::format("v{:02d}", i); }

struct SweepRun {
  std::string id, variant, model;
  std::uint64_t seed = 0;
  json overrides;
  train::TrainerOptions options;
  fs::path dir;
  json config;  // the record's configuration
};

std::vector<SweepRun> Runs(const SweepConfig& config, const fs::path& out) {
  std::vector<SweepRun> runs;
  const auto variants = SweepVariants(config);
  json data = json::array();
  for (const auto& d : config.data) data.push_back(fs::absolute(d).string());
  for (std::size_t v = 0; v < variants.size(); ++v) {
    for (const auto& model : config.models) {
      for (const auto seed : config.seeds) {
        SweepRun run;
        run.variant = VariantName(v);
        run.model = model;
        run.seed = seed;
        run.overrides = variants[v];
        run.id = fmt::format("train-{}-{}-seed{}", run.variant, model, seed);
        run.options = PresetTrainerOptions(model, config.preset);
        json options = run.options;
        options.update(variants[v]);
        options["seed"] = seed;
        try {
          run.options = options.get<train::TrainerOptions>();
        } catch (const std::exception& e) {
          throw OptionsError(fmt::format("sweep: variant {} ({}): {}", run.variant, variants[v].dump(), e.what()));
        }
        std::string error;
        if (!run.options.IsValid(&error)) {
          throw OptionsError(fmt::format("sweep: variant {} ({}): {}", run.variant, variants[v].dump(), error));
        }
        run.options.num_threads = 0;  // the job's own count; not part of the hash
        run.dir = out / "models" / run.variant / fmt::format("{}-seed{}", model, seed);
        run.config = {{"data", data}, {"train_scenes", config.train_scenes}, {"options", run.options}};
        runs.push_back(std::move(run));
      }
    }
  }
  return runs;
}

json SummaryConfig(const std::vector<SweepRun>& runs) {
  json ids = json::array();
  for (const auto& r : runs) ids.push_back(ConfigHash(r.config));
  return json{{"runs", ids}};
}

void WriteSummary(const std::vector<SweepRun>& runs, const fs::path& out) {
  std::set<std::string> sets;
  std::vector<json> results;
  for (const auto& r : runs) {
    const auto record = ReadStageRecord(out, r.id);
    results.push_back(record && record->results.is_object() ? record->results : json::object());
    // A named json: items() of the temporary that value() returns would dangle in the loop.
    const json mse = results.back().value("final_mse", json::object());
    for (const auto& [name, value] : mse.items()) sets.insert(name);
  }
  std::ostringstream csv;
  csv << "variant,overrides,model,seed,steps,final_train_loss";
  for (const auto& s : sets) csv << ",mse_" << s;
  csv << "\n";
  for (std::size_t i = 0; i < runs.size(); ++i) {
    const auto& r = runs[i];
    std::string overrides = r.overrides.dump();
    std::string quoted = "\"";
    for (char c : overrides) quoted += c == '"' ? std::string("\"\"") : std::string(1, c);
    quoted += "\"";
    csv << r.variant << "," << quoted << "," << r.model << "," << r.seed << "," << results[i].value("steps", 0L) << ","
        << fmt::format("{}", results[i].value("final_train_loss", 0.0));
    for (const auto& s : sets) {
      const json mse = results[i].value("final_mse", json::object()).value(s, json());
      csv << "," << (mse.is_number() ? fmt::format("{}", mse.get<double>()) : std::string());
    }
    csv << "\n";
  }
  WriteFileAtomically(out / "sweep.csv", csv.str());
  std::cout << csv.str();
}

}  // namespace

SweepConfig LoadSweepConfig(const fs::path& file) {
  const YAML::Node root = LoadYamlFileStrictly(file);
  if (!root.IsMap()) throw InputError(file.string(), 1, "", "must be a map of keys");
  SweepConfig c;
  for (const auto& kv : root) {
    const std::string key = kv.first.as<std::string>();
    const YAML::Node& v = kv.second;
    const std::size_t line = kv.first.Mark().line + 1;
    if (key == "data") {
      c.data = List<std::string>(file, v, key);
    } else if (key == "train_scenes") {
      c.train_scenes = List<std::string>(file, v, key);
    } else if (key == "preset") {
      c.preset = v.as<std::string>();
      const auto& names = TrainerPresetNames();
      if (std::find(names.begin(), names.end(), c.preset) == names.end()) {
        throw InputError(file.string(), line, key, "'" + c.preset + "' is not smoke, quick or paper");
      }
    } else if (key == "models") {
      c.models = List<std::string>(file, v, key);
      for (const auto& m : c.models) {
        if (m != "fe" && m != "node") throw InputError(file.string(), line, key, "'" + m + "' is not fe or node");
      }
    } else if (key == "seeds") {
      c.seeds = List<std::uint64_t>(file, v, key);
    } else if (key == "grid") {
      if (!v.IsMap()) throw InputError(file.string(), v.Mark().line + 1, key, "must be a map option -> list of values");
      const json known = train::TrainerOptions{};
      for (const auto& option : v) {
        const std::string name = option.first.as<std::string>();
        const std::string field = key + "." + name;
        const std::size_t at = option.first.Mark().line + 1;
        if (!known.contains(name) || name == "model" || name == "seed" || name == "num_threads") {
          throw InputError(file.string(), at, field,
                           "not a trainer option a sweep can vary (seeds: 'seeds'; options: learning_rate, steps, "
                           "functions_per_batch, example_points, query_points, grad_clip_norm, eval_every, ...)");
        }
        if (!option.second.IsSequence() || option.second.size() == 0) {
          throw InputError(file.string(), at, field, "must be a non-empty list of values");
        }
        std::vector<json> values;
        for (const auto& value : option.second) values.push_back(ScalarToJson(value));
        c.grid.emplace_back(name, values);
      }
    } else {
      throw InputError(file.string(), line, key, "unknown key (known: data, train_scenes, preset, models, seeds, grid)");
    }
  }
  if (c.data.empty()) throw InputError(file.string(), 1, "data", "required: the logs to train on");
  // Every variant must make valid trainer options: checked now, before any job runs.
  Runs(c, "unused");
  return c;
}

json SweepConfigToJson(const SweepConfig& c) {
  json grid = json::array();
  for (const auto& [name, values] : c.grid) grid.push_back({{"option", name}, {"values", values}});
  return json{{"data", c.data},     {"train_scenes", c.train_scenes}, {"preset", c.preset},
              {"models", c.models}, {"seeds", c.seeds},               {"grid", grid}};
}

SweepConfig SweepConfigFromJson(const json& j) {
  SweepConfig c;
  c.data = j.at("data").get<std::vector<std::string>>();
  c.train_scenes = j.at("train_scenes").get<std::vector<std::string>>();
  c.preset = j.at("preset").get<std::string>();
  c.models = j.at("models").get<std::vector<std::string>>();
  c.seeds = j.at("seeds").get<std::vector<std::uint64_t>>();
  for (const auto& g : j.at("grid")) c.grid.emplace_back(g.at("option").get<std::string>(), g.at("values").get<std::vector<json>>());
  return c;
}

std::vector<json> SweepVariants(const SweepConfig& config) {
  std::vector<json> variants;
  Combine(config.grid, 0, json::object(), &variants);
  return variants;
}

JobGraph SweepJobGraph(const SweepConfig& config, const fs::path& out_dir, const fs::path& terrafe_binary) {
  const fs::path out = fs::absolute(out_dir);
  const auto runs = Runs(config, out);
  JobGraph graph;
  std::vector<std::string> ids;
  auto job = [&](const std::string& id, const std::string& kind) {
    GraphJob g;
    g.id = id;
    g.kind = kind;
    g.argv = {terrafe_binary.string(), "sweep", "--out", out.string(), "--job", id};
    g.log = out / "jobs" / id / "log.txt";
    return g;
  };
  for (const auto& r : runs) {
    GraphJob g = job(r.id, "train");
    g.done = StageFinished(out, r.id, r.config, {r.dir / "checkpoint" / "manifest.json"});
    g.folder = r.dir.lexically_relative(out);
    ids.push_back(r.id);
    graph.jobs.push_back(std::move(g));
  }
  GraphJob summary = job("summary", "gather");
  summary.needs = ids;
  summary.done = StageFinished(out, "summary", SummaryConfig(runs), {out / "sweep.csv"});
  graph.jobs.push_back(std::move(summary));
  return graph;
}

ExecutorReport RunSweep(const SweepConfig& config, const fs::path& out, const fs::path& terrafe_binary,
                        const ExecutorOptions& executor) {
  fs::create_directories(out);
  const JobGraph graph = SweepJobGraph(config, out, terrafe_binary);
  std::optional<FolderLock> lock;
  if (!executor.dry_run) {
    lock.emplace(out);
    WriteFileAtomically(out / "sweep_config.json", SweepConfigToJson(config).dump(2) + "\n");
    WriteFileAtomically(out / "jobs" / "request.json", SweepConfigToJson(config).dump(2) + "\n");
  }
  return RunJobGraph(graph, out, executor);
}

void RunSweepJob(const fs::path& out_dir, const std::string& id, int threads) {
  const fs::path out = fs::absolute(out_dir);
  const fs::path request_path = out / "jobs" / "request.json";
  SweepConfig config;
  try {
    config = SweepConfigFromJson(json::parse(ReadFile(request_path)));
  } catch (const json::exception& e) {
    throw InputError(request_path.string(), 0, "", std::string("not a sweep request (") + e.what() + ")");
  }
  const auto runs = Runs(config, out);
  if (id == "summary") {
    const json summary_config = SummaryConfig(runs);
    RunAsGraphJob(out, id, ConfigHash(summary_config), [&] {
      bool skipped = false;
      RunStage(out, id, summary_config, {}, {out / "sweep.csv"}, [&] {
        WriteSummary(runs, out);
        return json::object();
      }, &skipped);
    });
    return;
  }
  const auto it = std::find_if(runs.begin(), runs.end(), [&](const SweepRun& r) { return r.id == id; });
  if (it == runs.end()) throw OptionsError("sweep --job: no job '" + id + "' in this sweep");
  const SweepRun& run = *it;
  RunAsGraphJob(out, id, ConfigHash(run.config), [&] {
    bool skipped = false;
    RunStage(out, id, run.config, run.dir, {run.dir / "checkpoint" / "manifest.json"}, [&] {
      std::vector<fs::path> paths(config.data.begin(), config.data.end());
      const auto loaded = LoadRuns(ExpandRunDirs(paths), data::PreprocessOptions{});
      TrainRunRequest request;
      request.options = run.options;
      request.options.num_threads = threads;
      request.train_scenes = config.train_scenes;
      request.run_paths = config.data;
      request.out = run.dir;
      request.show_progress = true;  // into the job's log: a line at every 10 %
      const auto summary = TrainOnRuns(request, loaded.sets);
      std::cout << summary.BriefReport() << "\n";
      json mse = json::object();
      for (const auto& [name, value] : summary.final_mse) mse[name] = value;
      return json{{"steps", summary.steps_done}, {"final_train_loss", summary.final_train_loss}, {"final_mse", mse},
                  {"wall_s", summary.wall_seconds}};
    }, &skipped);
  });
}

}  // namespace terrafe::experiments
