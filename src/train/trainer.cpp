// The LibTorch training loop (the only LibTorch translation unit of train/).
#include "terrafe/train/trainer.h"

#include <atomic>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <iostream>
#include <limits>
#include <memory>
#include <optional>
#include <regex>
#include <set>
#include <sstream>
#include <cstring>

#include <nlohmann/json.hpp>

#include "terrafe/adapt/rollout_fit.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/core/progress.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"
#include "terrafe/train/evaluate.h"
#include "terrafe/train/metrics_csv.h"
#include "terrafe/train/native_engine.h"
#include "multistep_loss.h"
#include "native/torch_bridge.h"
#include "torch_networks.h"

namespace terrafe::train {
namespace fs = std::filesystem;
using models::torch_impl::BasisNetwork;

bool LossOptions::IsDefault() const { return *this == LossOptions{}; }

int LossOptions::HorizonAt(long done) const {
  if (horizon_schedule_steps <= 0 || done >= horizon_schedule_steps) return horizon_steps;
  return 1 + static_cast<int>((static_cast<long>(horizon_steps - 1) * std::max(done, 0L)) / horizon_schedule_steps);
}

std::string ToString(TrainEngine engine) { return engine == TrainEngine::kNative ? "native" : "libtorch"; }

TrainEngine ParseTrainEngine(const std::string& name) {
  if (name == "libtorch") return TrainEngine::kLibTorch;
  if (name == "native") return TrainEngine::kNative;
  throw std::invalid_argument("training engine '" + name + "': must be libtorch or native");
}

bool TrainerOptions::IsValid(std::string* error) const {
  OptionsChecker check("TrainerOptions");
  std::string model_error;
  // Validated first: the rule is read as a view of model_error, which must be filled by then
  // (argument evaluation order is unspecified).
  const bool model_ok = model.IsValid(&model_error);
  check.Require(model_ok, "model", "{...}", model_error);
  check.Require(steps >= 1, "steps", steps, "must be >= 1");
  check.Require(learning_rate > 0 && learning_rate < 1, "learning_rate", learning_rate, "must be in (0, 1)");
  check.Require(grad_clip_norm > 0, "grad_clip_norm", grad_clip_norm, "must be > 0");
  check.Require(functions_per_batch >= 1 && functions_per_batch <= kMaxFunctionsPerBatch, "functions_per_batch",
                functions_per_batch, "must be in [1, " + std::to_string(kMaxFunctionsPerBatch) + "]");
  check.Require(example_points >= 1, "example_points", example_points, "must be >= 1");
  check.Require(query_points >= 1, "query_points", query_points, "must be >= 1");
  // In 64 bits: the product of three ints overflows int.
  const long long batch_points = static_cast<long long>(functions_per_batch) *
                                 (static_cast<long long>(example_points) + static_cast<long long>(query_points));
  check.Require(batch_points <= kMaxBatchPoints, "functions_per_batch × (example_points + query_points)", batch_points,
                "must be <= " + std::to_string(kMaxBatchPoints) + " points per step");
  check.Require(eval_every >= 1, "eval_every", eval_every, "must be >= 1");
  check.Require(checkpoint_every >= 1, "checkpoint_every", checkpoint_every, "must be >= 1");
  check.Require(eval_examples >= 1, "eval_examples", eval_examples, "must be >= 1");
  check.Require(eval_max_queries >= 0, "eval_max_queries", eval_max_queries, "must be >= 0");
  check.Require(num_threads >= 0, "num_threads", num_threads, "must be >= 0 (0 = all cores)");
  check.Require(loss.horizon_steps >= 1 && loss.horizon_steps <= 1000, "loss.horizon_steps", loss.horizon_steps,
                "must be in [1, 1000]");
  check.Require(loss.horizon_schedule_steps >= 0, "loss.horizon_schedule_steps", loss.horizon_schedule_steps,
                "must be >= 0 (0 = the full horizon from the first step)");
  check.Require(loss.backprop_steps >= 0, "loss.backprop_steps", loss.backprop_steps,
                "must be >= 0 (0 = back-propagate through the whole window)");
  bool any_weight = false;
  for (std::size_t c = 0; c < loss.component_weights.size(); ++c) {
    const double w = loss.component_weights[c];
    check.Require(std::isfinite(w) && w >= 0.0, "loss.component_weights[" + std::to_string(c) + "]", w,
                  "must be finite and >= 0");
    any_weight = any_weight || w > 0.0;
  }
  check.Require(any_weight, "loss.component_weights", "[0, ...]", "needs at least one weight > 0");
  if (engine == TrainEngine::kNative) {
    check.Require(!model.residual, "engine", "native",
                  "the native engine (--engine native) does not train FE + Res (--model fe-res, model.residual); "
                  "use --engine libtorch");
    check.Require(loss.horizon_steps == 1, "loss.horizon_steps", loss.horizon_steps,
                  "the native engine (engine: native) has only the one-step loss (1); use engine: libtorch");
  }
  return check.Finish(error);
}

void to_json(nlohmann::json& j, const TrainerOptions& o) {
  j = nlohmann::json{{"model", o.model},
                     {"steps", o.steps},
                     {"learning_rate", o.learning_rate},
                     {"grad_clip_norm", o.grad_clip_norm},
                     {"functions_per_batch", o.functions_per_batch},
                     {"example_points", o.example_points},
                     {"query_points", o.query_points},
                     {"eval_every", o.eval_every},
                     {"checkpoint_every", o.checkpoint_every},
                     {"eval_examples", o.eval_examples},
                     {"eval_max_queries", o.eval_max_queries},
                     {"seed", o.seed},
                     {"num_threads", o.num_threads},
                     {"bf16_matmuls", o.bf16_matmuls}};
  // Only when set: configs and stage hashes of one-step trainings stay as they were.
  if (!o.loss.IsDefault()) {
    j["loss"] = nlohmann::json{{"horizon_steps", o.loss.horizon_steps},
                               {"horizon_schedule_steps", o.loss.horizon_schedule_steps},
                               {"backprop_steps", o.loss.backprop_steps},
                               {"component_weights", o.loss.component_weights}};
  }
  if (o.engine != TrainEngine::kLibTorch) j["engine"] = ToString(o.engine);
  if (!o.keep_best_on.empty()) j["keep_best_on"] = o.keep_best_on;
}

namespace {

void LossFromJson(const nlohmann::json& j, LossOptions& loss) {
  if (!j.is_object()) throw std::invalid_argument("trainer option 'loss' must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    auto integer = [&](int* out) {
      if (!value.is_number_integer()) {
        throw std::invalid_argument("trainer option 'loss." + key + "' = " + value.dump() + ": must be an integer");
      }
      const auto v = value.get<std::int64_t>();
      if (v < 0 || v > 100000000) {
        throw std::invalid_argument("trainer option 'loss." + key + "' = " + value.dump() + ": out of range");
      }
      *out = static_cast<int>(v);
    };
    if (key == "horizon_steps") integer(&loss.horizon_steps);
    else if (key == "horizon_schedule_steps") integer(&loss.horizon_schedule_steps);
    else if (key == "backprop_steps") integer(&loss.backprop_steps);
    else if (key == "component_weights") {
      if (!value.is_array() || value.size() != 6) {
        throw std::invalid_argument("trainer option 'loss.component_weights' = " + value.dump() +
                                    ": must be an array of 6 numbers (dx_b, dy_b, dpsi, dvx, dvy, dwz)");
      }
      for (std::size_t c = 0; c < 6; ++c) {
        if (!value[c].is_number()) {
          throw std::invalid_argument("trainer option 'loss.component_weights[" + std::to_string(c) +
                                      "]' = " + value[c].dump() + ": must be a number");
        }
        loss.component_weights[c] = value[c].get<double>();
      }
    } else {
      throw std::invalid_argument("unknown trainer option 'loss." + key +
                                  "' (known: horizon_steps, horizon_schedule_steps, backprop_steps, component_weights)");
    }
  }
}

}  // namespace

void from_json(const nlohmann::json& j, TrainerOptions& o) {
  if (!j.is_object()) throw std::invalid_argument("trainer options must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "model") o.model = value.get<models::ModelConfig>();
    else if (key == "steps") o.steps = value.get<int>();
    else if (key == "learning_rate") o.learning_rate = value.get<double>();
    else if (key == "grad_clip_norm") o.grad_clip_norm = value.get<double>();
    else if (key == "functions_per_batch") o.functions_per_batch = value.get<int>();
    else if (key == "example_points") o.example_points = value.get<int>();
    else if (key == "query_points") o.query_points = value.get<int>();
    else if (key == "eval_every") o.eval_every = value.get<int>();
    else if (key == "checkpoint_every") o.checkpoint_every = value.get<int>();
    else if (key == "eval_examples") o.eval_examples = value.get<int>();
    else if (key == "eval_max_queries") o.eval_max_queries = value.get<int>();
    else if (key == "seed") o.seed = value.get<std::uint64_t>();
    else if (key == "num_threads") o.num_threads = value.get<int>();
    else if (key == "bf16_matmuls") o.bf16_matmuls = value.get<bool>();
    else if (key == "loss") LossFromJson(value, o.loss);
    else if (key == "engine") {
      if (!value.is_string()) throw std::invalid_argument("trainer option 'engine' = " + value.dump() + ": must be a string");
      o.engine = ParseTrainEngine(value.get<std::string>());
    }
    else if (key == "keep_best_on") {
      if (!value.is_string()) {
        throw std::invalid_argument("trainer option 'keep_best_on' = " + value.dump() + ": must be a string");
      }
      o.keep_best_on = value.get<std::string>();
    }
    else throw std::invalid_argument("unknown trainer option '" + key + "'");
  }
}

std::string TrainSummary::BriefReport() const {
  std::ostringstream out;
  if (already_complete) {
    out << "nothing to train: the checkpoint is already at the " << steps_done
        << " steps requested; its final train loss " << final_train_loss;
    for (const auto& [name, mse] : final_mse) out << "; " << name << " MSE " << mse;
    out << "; checkpoint " << checkpoint_dir;
    return out.str();
  }
  out << "trained " << steps_done << " steps";
  if (resumed_from_step > 0) {
    out << " (resumed from step " << resumed_from_step << (optimizer_reset ? " with a fresh optimizer state" : "")
        << ")";
  }
  out << " in " << FormatDuration(wall_seconds) << " (" << steps_per_second << " steps/s); final train loss "
      << final_train_loss;
  for (const auto& [name, mse] : final_mse) out << "; " << name << " MSE " << mse;
  out << "; checkpoint " << checkpoint_dir;
  if (!best_dir.empty()) {
    if (best_step > 0) out << "; best " << best_dir << " (step " << best_step << ", MSE " << best_mse << ")";
    else out << "; no finite evaluation to keep in " << best_dir;
  }
  return out.str();
}

std::string FingerprintData(const std::vector<SceneData>& scenes) {
  std::string combined;
  for (const auto& scene : scenes) {
    combined += scene.scene + ":" +
                models::HashBytes(scene.train.data(), scene.train.size() * sizeof(data::Transition)) + ":" +
                models::HashBytes(scene.test.data(), scene.test.size() * sizeof(data::Transition)) + ";";
  }
  return models::HashBytes(combined.data(), combined.size());
}

namespace {

std::atomic<bool> g_interrupted{false};

// LibTorch allocates and frees the large activation buffers of every step; glibc
// serves those with fresh mmap()s, so each step pays page faults on ~1 GB (measured:
// 42 % of the paper-size FE step in the kernel). Keeping freed memory in the heap
// instead makes the paper-size FE step ~30 % faster with identical results.
void KeepFreedMemoryInTheHeap() {
#if defined(__GLIBC__)
  mallopt(M_MMAP_MAX, 0);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
}
extern "C" void HandleInterrupt(int) { g_interrupted = true; }

// Rows [s (6, pose zeroed), u (2), dt (1), dx (6)] of one scene's transitions.
torch::Tensor PackTransitions(const std::vector<data::Transition>& transitions) {
  auto packed = torch::empty({static_cast<long>(transitions.size()), 15}, torch::kFloat32);
  auto acc = packed.accessor<float, 2>();
  for (std::size_t i = 0; i < transitions.size(); ++i) {
    const auto& t = transitions[i];
    const long r = static_cast<long>(i);
    for (int c = 0; c < 3; ++c) acc[r][c] = 0.0f;
    for (int c = 3; c < 6; ++c) acc[r][c] = static_cast<float>(t.state[c]);
    acc[r][6] = static_cast<float>(t.command[0]);
    acc[r][7] = static_cast<float>(t.command[1]);
    acc[r][8] = static_cast<float>(t.dt);
    for (int c = 0; c < 6; ++c) acc[r][9 + c] = static_cast<float>(t.delta[c]);
  }
  return packed;
}

// `count` indices into [0, n): distinct when n allows, with replacement otherwise.
std::vector<long> SampleIndices(long n, long count, Rng& rng) {
  std::vector<long> out(static_cast<std::size_t>(count));
  if (n >= count) {
    // Partial Fisher–Yates on a sparse permutation.
    std::unordered_map<long, long> swapped;
    for (long i = 0; i < count; ++i) {
      const long j = rng.UniformInt(i, n - 1);
      const long vi = swapped.count(i) ? swapped[i] : i;
      const long vj = swapped.count(j) ? swapped[j] : j;
      out[static_cast<std::size_t>(i)] = vj;
      swapped[j] = vi;
    }
  } else {
    for (auto& index : out) index = rng.UniformInt(0, n - 1);
  }
  return out;
}

struct MetricsRow {
  long step;
  double wall_s;
  double train_loss;
  std::vector<double> mse;
};

void WriteMetrics(const fs::path& path, const std::vector<EvalSet>& eval_sets, const std::vector<MetricsRow>& rows) {
  AtomicFileWriter writer(path);
  auto& out = writer.stream();
  out << "step,wall_s,train_loss";
  for (const auto& set : eval_sets) out << ",mse_" << set.name;
  out << "\n";
  out.precision(9);
  for (const auto& row : rows) {
    out << row.step << "," << row.wall_s << "," << row.train_loss;
    for (double v : row.mse) out << "," << v;
    out << "\n";
  }
  writer.Commit();
}

// The rows of an earlier run's metrics.csv up to `up_to_step` (a resumed run rewrites the rest).
std::vector<MetricsRow> ReadMetrics(const fs::path& path, long up_to_step, std::size_t num_sets) {
  std::vector<MetricsRow> rows;
  if (!fs::exists(path)) return rows;
  for (const auto& values : ReadMetricsCsv(path).rows) {
    if (values.size() != 3 + num_sets) continue;
    const long step = static_cast<long>(values[0]);
    if (step > up_to_step) continue;
    rows.push_back({step, values[1], values[2], std::vector<double>(values.begin() + 3, values.end())});
  }
  return rows;
}

// Refuses to go on from rows of metrics.csv that lack an evaluation the run made: every
// eval_every steps up to `up_to_step`, and at `up_to_step` itself when `final` (the last
// step of a finished run is always evaluated). Rows of an earlier, shorter step target
// (evaluated at that target) may be there besides. A gap means the file was truncated,
// damaged or deleted; resuming on it would write a curve with a hole in it.
void CheckMetricsComplete(const fs::path& path, const std::vector<MetricsRow>& rows, int eval_every, long up_to_step,
                          bool final) {
  std::set<long> have;
  for (const auto& row : rows) have.insert(row.step);
  std::vector<long> missing;
  for (long step = eval_every; step <= up_to_step; step += eval_every) {
    if (!have.count(step)) missing.push_back(step);
  }
  if (final && up_to_step > 0 && up_to_step % eval_every != 0 && !have.count(up_to_step)) missing.push_back(up_to_step);
  if (missing.empty()) return;
  std::string steps;
  for (std::size_t i = 0; i < missing.size() && i < 5; ++i) steps += (i ? ", " : "") + std::to_string(missing[i]);
  if (missing.size() > 5) steps += ", ... (" + std::to_string(missing.size()) + " in all)";
  throw models::CheckpointError(
      path.string() + ": " + (fs::exists(path) ? "lacks" : "is missing, with") + " the evaluation(s) of step(s) " +
      steps + " that the checkpoint at step " + std::to_string(up_to_step) +
      " made (the file was truncated or deleted); continuing would leave a gap in the training curve: restore it, "
      "or train into a new --out");
}

// The integrity hash of checkpoint files written here (the optimizer state): SHA-256, as for the weights.
std::string HashForIntegrity(const fs::path& file) { return models::WeightsHash(file); }

// "NaN", "inf" or the number (std::to_string prints glibc's "-nan").
std::string FormatValue(double value) {
  if (std::isnan(value)) return "NaN";
  std::ostringstream out;
  out << value;
  return out.str();
}

// A LibTorch message's first line, without its C++ backtrace.
std::string TorchMessage(const c10::Error& error) {
  std::string text = error.what_without_backtrace();
  const auto newline = text.find('\n');
  if (newline != std::string::npos) text.resize(newline);
  return text;
}

// Training runs in float32: refuse, before any step, values it cannot hold (they end
// in a singular ridge solve or a NaN loss several layers later).
void CheckTrainable(const std::string& what, const std::vector<data::Transition>& transitions) {
  static const char* const kStateNames[] = {"px", "py", "psi", "vx", "vy", "wz"};
  static const char* const kCommandNames[] = {"v_cmd", "w_cmd"};
  constexpr double kFloatMax = std::numeric_limits<float>::max();
  auto check = [&](std::size_t i, const std::string& field, double value) {
    if (std::isfinite(value) && std::abs(value) <= kFloatMax) return;
    std::ostringstream message;
    message << what << ", transition " << i << ": " << field << " = " << value
            << " is not a finite float32 value; training stopped before step 1 (check the logs this set came from "
               "with 'terrafe data stats')";
    throw TrainingError(message.str());
  };
  for (std::size_t i = 0; i < transitions.size(); ++i) {
    const auto& t = transitions[i];
    // The pose columns are zeroed for the networks (pose invariance).
    for (int c = 3; c < kStateDim; ++c) check(i, std::string("state ") + kStateNames[c], t.state[c]);
    for (int c = 0; c < kCommandDim; ++c) check(i, std::string("command ") + kCommandNames[c], t.command[c]);
    check(i, "dt", t.dt);
    for (int c = 0; c < kStateDim; ++c) check(i, std::string("delta ") + kStateNames[c], t.delta[c]);
  }
}

// A resumed run continues the same training: only the step target and the thread
// count may change, or the written config would contradict the checkpoint.
void CheckSameTraining(const nlohmann::json& recorded, const nlohmann::json& requested, const fs::path& dir) {
  if (!recorded.is_object()) return;
  std::string differences;
  for (const auto& [key, value] : requested.items()) {
    // The engine may change: both train the same model from the same checkpoint.
    if (key == "steps" || key == "num_threads" || key == "loss" || key == "keep_best_on" || key == "engine" ||
        !recorded.contains(key) || recorded[key] == value) {
      continue;
    }
    if (!differences.empty()) differences += "; ";
    differences += key + ": checkpoint " + recorded[key].dump() + ", now " + value.dump();
  }
  // Written only when not the default (to_json), so absent on either side means the default:
  // "loss" the one-step loss; "keep_best_on" off (a best model is chosen over all of a run's
  // evaluations, so the selection may not appear, change or disappear on a resume).
  for (const auto& [key, default_name] : {std::pair<const char*, const char*>{"loss", "one-step (default)"},
                                          std::pair<const char*, const char*>{"keep_best_on", "off"}}) {
    const nlohmann::json absent;  // null
    const auto was = recorded.contains(key) ? recorded[key] : absent;
    const auto now = requested.contains(key) ? requested[key] : absent;
    if (was == now) continue;
    auto text = [&](const nlohmann::json& v) { return v.is_null() ? std::string(default_name) : v.dump(); };
    if (!differences.empty()) differences += "; ";
    differences += std::string(key) + ": checkpoint " + text(was) + ", now " + text(now);
  }
  if (!differences.empty()) {
    throw models::CheckpointError(dir.string() + ": was trained with other options (" + differences +
                                  "); resume with the same options or train into a new --out");
  }
}

// Loads the Adam state the manifest names after checking its hash. A missing,
// unhashed, corrupted or unreadable state is refused unless `reset` (then Adam
// starts afresh and false is returned).
bool RestoreOptimizer(torch::optim::Adam& optimizer, const fs::path& dir, const models::CheckpointManifest& manifest,
                      bool reset) {
  static const std::regex kOptimizerPattern(R"(optimizer-\d+\.pt)");
  const std::string file = manifest.resume.value("optimizer_file", std::string());
  const std::string recorded_hash = manifest.resume.value("optimizer_hash", std::string());
  const fs::path path = dir / file;
  std::string problem;
  if (!std::regex_match(file, kOptimizerPattern)) {
    problem = "the manifest names no optimizer state file";
  } else if (!fs::is_regular_file(path)) {
    problem = "the optimizer state " + path.string() + " is missing";
  } else if (recorded_hash.empty()) {
    problem = "the manifest records no hash for the optimizer state " + path.string() + " (an older checkpoint)";
  } else if (const std::string hash = HashForIntegrity(path); hash != recorded_hash) {
    problem = "the optimizer state " + path.string() + " is corrupted (hash " + hash + ", the manifest says " +
              recorded_hash + ")";
  } else {
    try {
      torch::load(optimizer, path.string());
      return true;
    } catch (const c10::Error& e) {
      problem = "cannot read the optimizer state " + path.string() + ": " + TorchMessage(e);
    }
  }
  if (!reset) {
    throw models::CheckpointError(dir.string() + ": cannot resume: " + problem +
                                  "; rerun with --reset-optimizer to continue the weights with a fresh Adam state "
                                  "(results then differ from an uninterrupted run), or train into a new --out");
  }
  std::cerr << "terrafe: warning: " << problem << "; continuing the weights with a fresh Adam state (--reset-optimizer)\n";
  return false;
}

// Why the ridge solve of a batch failed or gave a non-finite loss: the first function
// whose basis increments or Gram matrix is not finite, named with its terrain.
// g: the example increments [k, B, n, 6].
std::string DiagnoseGram(const torch::Tensor& g, const std::vector<std::size_t>& function_scenes,
                         const std::vector<SceneData>& scenes) {
  torch::NoGradGuard no_grad;
  const auto k = g.size(0), b = g.size(1), n = g.size(2);
  const auto columns = g.detach().permute({1, 2, 3, 0}).reshape({b, n * kStateDim, k});
  const auto gram = torch::bmm(columns.transpose(1, 2), columns) / static_cast<double>(n);
  for (long f = 0; f < b; ++f) {
    const std::string function = "function " + std::to_string(f) + " of the batch (terrain '" +
                                 scenes[function_scenes[static_cast<std::size_t>(f)]].scene + "')";
    if (!torch::isfinite(columns[f]).all().item<bool>()) {
      return "the basis increments of " + function + " are not finite, so its Gram matrix is not either";
    }
    if (!torch::isfinite(gram[f]).all().item<bool>()) {
      std::ostringstream message;
      message << "the Gram matrix of " << function << " is not finite (basis increments up to "
              << columns[f].abs().max().item<double>() << ", beyond float32 once squared)";
      return message.str();
    }
  }
  return "the Gram matrices are finite but singular (ridge_lambda 0 and too few distinct example points?)";
}

}  // namespace

namespace {

TrainSummary TrainOrThrowTorch(const TrainerOptions& options, const std::vector<SceneData>& scenes,
                               const std::vector<EvalSet>& eval_sets, const fs::path& out_dir,
                               const TrainRunOptions& run) {
  Validate(options);
  if (scenes.empty()) throw std::invalid_argument("training needs at least one scene");
  for (const auto& scene : scenes) {
    if (scene.train.size() < 2) {
      throw std::invalid_argument("scene '" + scene.scene + "' has " + std::to_string(scene.train.size()) +
                                  " training transitions; at least 2 are needed");
    }
    CheckTrainable("training data of scene '" + scene.scene + "'", scene.train);
  }
  for (const auto& set : eval_sets) CheckTrainable("evaluation set '" + set.name + "'", set.transitions);
  const bool is_fe = options.model.kind == models::ModelKind::kFunctionEncoder;
  // The multi-step loss needs windows of H chained transitions in every training scene.
  const int horizon = options.loss.horizon_steps;
  const bool multistep = horizon > 1;
  std::vector<PackedWindows> windows;
  if (multistep) {
    for (const auto& scene : scenes) {
      windows.push_back(PackWindows(scene.train, horizon));
      if (windows.back().size() == 0) {
        std::size_t longest = scene.train.empty() ? 0 : 1;
        for (std::size_t h = 2; h <= scene.train.size(); ++h) {
          if (adapt::ChainWindowStarts(scene.train, static_cast<int>(h)).empty()) break;
          longest = h;
        }
        throw TrainingError("training data of scene '" + scene.scene + "': no " + std::to_string(horizon) +
                            " consecutive transitions for loss.horizon_steps = " + std::to_string(horizon) +
                            " (its longest chain has " + std::to_string(longest) +
                            "); a random train/test split breaks chains: split contiguously or shorten the horizon");
      }
    }
  }
  if (options.num_threads > 0) torch::set_num_threads(options.num_threads);
  KeepFreedMemoryInTheHeap();
  const fs::path checkpoint_dir = out_dir / "checkpoint";
  const std::string fingerprint = FingerprintData(scenes);
  const nlohmann::json options_json = options;

  // An existing checkpoint must be this training's, and not past the requested steps,
  // before anything is written.
  std::optional<models::CheckpointManifest> resumed;
  if (!fs::exists(checkpoint_dir / "manifest.json") && fs::is_directory(checkpoint_dir)) {
    // The runtime model is written only after a manifest commits: with it (or its weights)
    // there and no manifest, the manifest of a committed checkpoint is gone. Its step, the
    // optimizer state it names and the hashes are lost with it, and training from step 0
    // would replace the weights: refuse. (Files of a first checkpoint whose manifest never
    // committed, optimizer-<n>.pt and weights-<n>.pt alone, are written again from step 0.)
    static const std::regex kCommitted(R"(model\.json|weights-\d+\.bin)");
    std::string left;
    for (const auto& entry : fs::directory_iterator(checkpoint_dir)) {
      const std::string name = entry.path().filename().string();
      if (std::regex_match(name, kCommitted)) left += (left.empty() ? "" : ", ") + name;
    }
    if (!left.empty()) {
      throw models::CheckpointError(checkpoint_dir.string() + ": has " + left +
                                    " but no manifest.json: the checkpoint cannot be resumed (its step, optimizer "
                                    "state and hashes are recorded there) and training from step 0 would overwrite "
                                    "it; restore manifest.json, or move " + checkpoint_dir.string() +
                                    " aside (or train into a new --out) to start again");
    }
  }
  if (fs::exists(checkpoint_dir / "manifest.json")) {
    resumed = models::ReadManifest(checkpoint_dir);
    models::CheckCompatible(*resumed, options.model);
    if (resumed->data_fingerprint != fingerprint) {
      throw models::CheckpointError(checkpoint_dir.string() +
                                    ": was trained on different data (fingerprint " + resumed->data_fingerprint +
                                    ", now " + fingerprint + "); use a new --out directory");
    }
    if (resumed->step > options.steps) {
      throw TrainingError(checkpoint_dir.string() + ": the checkpoint is already at step " +
                          std::to_string(resumed->step) + ", past the " + std::to_string(options.steps) +
                          " steps requested, and a run cannot be shortened; ask for --steps " +
                          std::to_string(resumed->step) + " or more to keep it, or train into a new --out");
    }
    CheckSameTraining(resumed->training, options_json, checkpoint_dir);
  }
  // keep_best_on: the evaluation set it names and the best kept so far (best/selection.json),
  // checked before anything is written.
  int best_set = -1;
  const fs::path best_dir = out_dir / "best";
  double best_mse = std::numeric_limits<double>::infinity();
  long best_step = 0;
  auto report_best = [&](TrainSummary& summary) {
    if (best_set < 0) return;
    summary.best_dir = best_dir.string();
    summary.best_step = best_step;
    summary.best_mse = best_step > 0 ? best_mse : 0.0;
  };
  if (!options.keep_best_on.empty()) {
    std::string names;
    for (std::size_t i = 0; i < eval_sets.size(); ++i) {
      if (eval_sets[i].name == options.keep_best_on) best_set = static_cast<int>(i);
      names += (i ? ", " : "") + eval_sets[i].name;
    }
    if (best_set < 0) {
      throw TrainingError("keep_best_on: '" + options.keep_best_on + "' is not an evaluation set of this training (" +
                          (names.empty() ? std::string("it has none") : "these are: " + names) + ")");
    }
    const fs::path selection_file = best_dir / "selection.json";
    if (fs::exists(best_dir) && !resumed) {
      // No checkpoint but a best/: this training killed before its first checkpoint (it starts
      // again from step 0 and will evaluate the same way: best/ is rebuilt), or another one.
      bool same = false;
      try {
        const auto kept = models::ReadManifest(best_dir);
        CheckSameTraining(kept.training, options_json, best_dir);
        same = kept.data_fingerprint == fingerprint && kept.training.is_object();
      } catch (const std::exception&) {  // no manifest, unreadable, or other options
        same = false;
      }
      if (!same) {
        throw TrainingError(best_dir.string() + ": is left from another training (there is no checkpoint to resume "
                            "here); remove it or train into another --out");
      }
      fs::remove_all(best_dir);
    }
    if (fs::exists(selection_file)) {
      try {
        const auto selection = nlohmann::json::parse(ReadFile(selection_file));
        const std::string set = selection.at("set").get<std::string>();
        if (set != options.keep_best_on) {
          throw TrainingError(selection_file.string() + ": the best model here was selected on '" + set +
                              "', this run asks for '" + options.keep_best_on + "'; use the same set or another --out");
        }
        best_mse = selection.at("mse").get<double>();
        best_step = selection.at("step").get<long>();
      } catch (const nlohmann::json::exception& e) {
        throw models::CheckpointError(selection_file.string() + ": unreadable (" + e.what() +
                                      "); remove best/ to select again from the next evaluation");
      }
    }
  }
  fs::create_directories(out_dir);
  // Temporaries of atomic writes that a kill interrupted (metrics.csv.tmp.<pid>.<n>, ...).
  static const std::regex kStaleTemp(R"(.+\.tmp\.\d+\.\d+)");
  for (const fs::path& dir : {out_dir, checkpoint_dir}) {
    if (!fs::is_directory(dir)) continue;
    for (const auto& entry : fs::directory_iterator(dir)) {
      if (entry.is_regular_file() && std::regex_match(entry.path().filename().string(), kStaleTemp)) {
        fs::remove(entry.path());
      }
    }
  }
  // Files of other steps that a kill between the manifest's commit and their removal left.
  if (resumed) {
    static const std::regex kStepFile(R"((optimizer|weights)-(\d+)\.(pt|bin))");
    const std::string keep_optimizer = resumed->resume.value("optimizer_file", std::string());
    for (const auto& entry : fs::directory_iterator(checkpoint_dir)) {
      const std::string name = entry.path().filename().string();
      std::smatch match;
      if (!entry.is_regular_file() || !std::regex_match(name, match, kStepFile)) continue;
      if (name == keep_optimizer || name == resumed->weights_file) continue;
      if (match[3] == "bin" && match[2] == std::to_string(resumed->step)) continue;
      fs::remove(entry.path());
    }
  }
  WriteFileAtomically(out_dir / "train_config.json", options_json.dump(2) + "\n");

  if (resumed && resumed->step == options.steps) {
    const auto rows = ReadMetrics(out_dir / "metrics.csv", resumed->step, eval_sets.size());
    CheckMetricsComplete(out_dir / "metrics.csv", rows, options.eval_every, resumed->step, /*final=*/true);
    TrainSummary summary;
    summary.steps_done = resumed->step;
    summary.resumed_from_step = resumed->step;
    summary.already_complete = true;
    const double logged_loss = rows.empty() ? std::numeric_limits<double>::quiet_NaN() : rows.back().train_loss;
    summary.final_train_loss = resumed->resume.value("last_train_loss", logged_loss);
    for (const auto& set : eval_sets) {
      const auto mse = resumed->metrics.find("mse_" + set.name);
      if (mse != resumed->metrics.end() && mse->is_number()) summary.final_mse.emplace_back(set.name, mse->get<double>());
    }
    summary.checkpoint_dir = checkpoint_dir.string();
    report_best(summary);
    // A checkpoint trained before runtime models existed gets one, with no training step.
    WriteTrainingRuntimeModel(checkpoint_dir, LoadCheckpoint(checkpoint_dir).bases, resumed->step, scenes,
                              /*only_if_stale=*/true);
    return summary;
  }

  torch::manual_seed(options.seed);
  BasisNetwork network(options.model);
  network->set_bf16_matmuls(options.bf16_matmuls);
  auto optimizer =
      std::make_unique<torch::optim::Adam>(network->parameters(), torch::optim::AdamOptions(options.learning_rate));
  long start_step = 0;
  bool optimizer_reset = false;
  nlohmann::json optimizer_resets = nlohmann::json::array();  // steps at which Adam restarted, over all resumes
  std::vector<MetricsRow> rows;
  // The train losses since the last evaluation (their mean is metrics.csv's next train_loss).
  double loss_sum = 0.0;
  long loss_count = 0;
  // Which engine trained which steps ([{"engine", "from_step"}], recorded in the manifest):
  // a checkpoint may move between the engines, and whoever adopts it can tell.
  nlohmann::json engines = nlohmann::json::array();
  if (resumed) {
    engines = resumed->resume.value("engines", nlohmann::json::array());
    if (!engines.is_array() || engines.empty()) {
      // Written before the history was: the engine of its (last) training options.
      const std::string engine = resumed->training.is_object() ? resumed->training.value("engine", std::string("libtorch"))
                                                               : std::string("libtorch");
      engines = nlohmann::json::array({{{"engine", engine}, {"from_step", 0}}});
    }
  }
  if (engines.empty() || engines.back().value("engine", std::string()) != ToString(options.engine)) {
    engines.push_back({{"engine", ToString(options.engine)}, {"from_step", resumed ? resumed->step : 0L}});
  }
  if (resumed) {
    {
      // Copy into the existing parameters: the optimizer holds references to them.
      const auto loaded = models::torch_impl::LoadNetwork(checkpoint_dir, *resumed);
      torch::NoGradGuard no_grad;
      auto target = network->parameters();
      const auto source = loaded->parameters();
      for (std::size_t i = 0; i < target.size(); ++i) target[i].copy_(source[i]);
    }
    optimizer_resets = resumed->resume.value("optimizer_reset_at_steps", nlohmann::json::array());
    if (!RestoreOptimizer(*optimizer, checkpoint_dir, *resumed, run.reset_optimizer)) {
      // A failed load may have left part of a state behind.
      optimizer = std::make_unique<torch::optim::Adam>(network->parameters(),
                                                       torch::optim::AdamOptions(options.learning_rate));
      optimizer_reset = true;
      optimizer_resets.push_back(resumed->step);
    }
    start_step = resumed->step;
    rows = ReadMetrics(out_dir / "metrics.csv", start_step, eval_sets.size());
    CheckMetricsComplete(out_dir / "metrics.csv", rows, options.eval_every, start_step, /*final=*/false);
    loss_sum = resumed->resume.value("loss_sum_since_eval", 0.0);
    loss_count = resumed->resume.value("loss_steps_since_eval", 0L);
  }

  std::vector<torch::Tensor> packed;
  for (const auto& scene : scenes) packed.push_back(PackTransitions(scene.train));
  const long num_examples = is_fe ? options.example_points : 0;
  const long points = options.example_points + options.query_points;
  const long b = options.functions_per_batch;
  // Multi-step: windows per function, about the network evaluations of the one-step queries.
  const long window_count = multistep ? (points - num_examples + horizon - 1) / horizon : 0;
  const torch::Tensor loss_weights = ComponentWeights(options.loss);
  // The native engine: the same batches, its own steps; the LibTorch network and Adam
  // state are synchronised with it only to save (the checkpoint format is theirs).
  std::unique_ptr<NativeEngine> native;
  std::vector<std::vector<float>> native_rows;
  std::vector<float> native_batch;
  if (options.engine == TrainEngine::kNative) {
    native = std::make_unique<NativeEngine>(options);
    CopyFromTorch(network, optimizer.get(), *native);
    for (const auto& scene : scenes) native_rows.push_back(PackTransitionRows(scene.train));
    native_batch.resize(static_cast<std::size_t>(b * points * kPackedColumns));
  }

  auto evaluate = [&](std::vector<double>* mse) {
    const models::BasisSet exported = native ? native->Export() : models::torch_impl::Export(network);
    for (std::size_t i = 0; i < eval_sets.size(); ++i) {
      OneStepOptions eval_options;
      eval_options.num_examples = options.eval_examples;
      eval_options.max_queries = options.eval_max_queries;
      eval_options.seed = options.seed * 1000003ULL + i;
      mse->push_back(EvaluateOneStep(exported, eval_sets[i].transitions, eval_options).mse);
    }
  };
  // The optimizer state first, then the weights and the manifest (the commit point),
  // then the files the new manifest no longer names; every file atomically, so a
  // failure (disk full) anywhere leaves the previous checkpoint complete.
  // The manifest of the weights at `step` with their evaluation (checkpoint/ and best/).
  auto manifest_at = [&](long step, const std::vector<double>& mse) {
    models::CheckpointManifest manifest;
    manifest.step = step;
    manifest.training = options_json;
    manifest.data_fingerprint = fingerprint;
    for (std::size_t i = 0; i < eval_sets.size() && i < mse.size(); ++i) manifest.metrics["mse_" + eval_sets[i].name] = mse[i];
    return manifest;
  };
  auto save = [&](long step, const std::vector<double>& last_mse, double last_loss) {
    if (native) CopyToTorch(*native, network, *optimizer);
    models::CheckpointManifest manifest = manifest_at(step, last_mse);
    const std::string optimizer_file = "optimizer-" + std::to_string(step) + ".pt";
    // Serialised in memory: LibTorch's own file writer ends in std::terminate on a full disk.
    std::ostringstream optimizer_bytes;
    torch::save(*optimizer, optimizer_bytes);
    WriteFileAtomically(checkpoint_dir / optimizer_file, optimizer_bytes.view());
    manifest.resume["optimizer_file"] = optimizer_file;
    manifest.resume["optimizer_hash"] = HashForIntegrity(checkpoint_dir / optimizer_file);
    manifest.resume["last_train_loss"] = last_loss;
    // The train loss of the steps since the last evaluation (metrics.csv's next train_loss is
    // their mean): a resumed run continues the sum, so its curve is the uninterrupted run's.
    if (loss_count > 0) {
      manifest.resume["loss_sum_since_eval"] = loss_sum;
      manifest.resume["loss_steps_since_eval"] = loss_count;
    }
    if (!optimizer_resets.empty()) manifest.resume["optimizer_reset_at_steps"] = optimizer_resets;
    manifest.resume["engines"] = engines;
    models::torch_impl::SaveCheckpoint(checkpoint_dir, network, manifest);
    WriteTrainingRuntimeModel(checkpoint_dir, models::torch_impl::Export(network), step, scenes);
    // Older states and the temporaries of writes a crash interrupted.
    static const std::regex kOptimizerPattern(R"(optimizer-\d+\.pt(\.tmp\.\d+\.\d+)?)");
    for (const auto& entry : fs::directory_iterator(checkpoint_dir)) {
      const auto name = entry.path().filename().string();
      if (name != optimizer_file && std::regex_match(name, kOptimizerPattern)) fs::remove(entry.path());
    }
  };

  // keep_best_on: the weights of the evaluation with the lowest MSE so far, as a checkpoint
  // folder (loadable by every command that takes --model) and the selection that chose it;
  // the selection last, so that a crash leaves it naming an older best, never a missing one.
  auto save_best = [&](long step, const std::vector<double>& mse) {
    if (native) CopyToTorch(*native, network, *optimizer);
    models::torch_impl::SaveCheckpoint(best_dir, network, manifest_at(step, mse));
    WriteTrainingRuntimeModel(best_dir, models::torch_impl::Export(network), step, scenes);
    const nlohmann::json selection = {
        {"set", options.keep_best_on},
        {"step", step},
        {"mse", mse[static_cast<std::size_t>(best_set)]},
        {"rule", "the lowest one-step MSE on '" + options.keep_best_on + "' over the evaluations every " +
                     std::to_string(options.eval_every) + " steps"}};
    WriteFileAtomically(best_dir / "selection.json", selection.dump(2) + "\n");
  };

  g_interrupted = false;
  auto previous_handler = std::signal(SIGINT, HandleInterrupt);
  const auto start = std::chrono::steady_clock::now();
  const double wall_offset = rows.empty() ? 0.0 : rows.back().wall_s;
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  std::unique_ptr<ProgressBar> progress;
  if (run.show_progress) {
    progress = std::make_unique<ProgressBar>("train " + models::ModelName(options.model), options.steps, start_step);
    progress->Update(start_step);
  }
  double loss_value = 0.0;
  std::vector<double> last_mse;
  long step = start_step;
  std::vector<std::size_t> function_scenes(static_cast<std::size_t>(b));
  // "training step 7 of 10 (terrains a, b)": the context of every error of a step.
  auto where = [&](long done) {
    std::set<std::string> names;
    for (const auto scene : function_scenes) names.insert(scenes[scene].scene);
    std::string text = "training step " + std::to_string(done) + " of " + std::to_string(options.steps) + " (" +
                       models::ModelName(options.model) + ", batch from terrain" + (names.size() > 1 ? "s" : "");
    for (const auto& name : names) text += (name == *names.begin() ? " " : ", ") + name;
    return text + ")";
  };
  const std::string kHint =
      "; the data may hold values too large for float32 training (check the logs with 'terrafe data stats') or the "
      "weights diverged (lower learning_rate, raise ridge_lambda); the last checkpoint is unchanged";
  try {
    for (; step < options.steps && !g_interrupted; ++step) {
      const long done = step + 1;
      // Stateless per-step sampling: a resumed run draws exactly the batches it would have.
      Rng rng = Rng(options.seed).Fork(static_cast<std::uint64_t>(step) + 1);
      torch::Tensor loss;
      if (multistep) {
        const int h = options.loss.HorizonAt(done);
        std::vector<torch::Tensor> example_parts, v0_parts, step_parts;
        for (long f = 0; f < b; ++f) {
          const auto scene = static_cast<std::size_t>(rng.UniformInt(0, static_cast<long>(scenes.size()) - 1));
          function_scenes[static_cast<std::size_t>(f)] = scene;
          if (is_fe) {
            const auto examples = SampleIndices(packed[scene].size(0), num_examples, rng);
            example_parts.push_back(packed[scene].index_select(0, torch::tensor(examples, torch::kLong)));
          }
          const auto chosen = torch::tensor(SampleIndices(windows[scene].size(), window_count, rng), torch::kLong);
          v0_parts.push_back(windows[scene].start_velocity.index_select(0, chosen));
          step_parts.push_back(windows[scene].steps.index_select(0, chosen));
        }
        torch::Tensor alpha, example_g;
        if (is_fe) {
          const auto examples = torch::stack(example_parts);  // [B, n, 15]
          const auto flat = examples.reshape({b * num_examples, 15});
          const auto split = models::torch_impl::SplitResidual(
              network->Increments(flat.slice(1, 0, 6), flat.slice(1, 6, 8), flat.slice(1, 8, 9).reshape({-1}))
                  .reshape({options.model.NumNetworks(), b, num_examples, kStateDim}),
              options.model);
          example_g = split.bases;
          try {
            alpha = models::torch_impl::FitCoefficients(
                example_g, models::torch_impl::FitTargets(examples.slice(2, 9, 15), split.residual),
                options.model.ridge_lambda);
          } catch (const c10::Error& e) {
            throw TrainingError(where(done) + ": the ridge solve for the coefficients failed (" + TorchMessage(e) +
                                "): " + DiagnoseGram(example_g, function_scenes, scenes) + kHint);
          }
        }
        loss = MultiStepLoss(network, alpha, torch::stack(v0_parts), torch::stack(step_parts), h,
                             options.loss.backprop_steps, loss_weights);
        loss_value = loss.item<double>();
        if (!std::isfinite(loss_value)) {
          throw TrainingError(where(done) + ": the " + std::to_string(h) + "-step training loss is " +
                              FormatValue(loss_value) + (is_fe ? ": " + DiagnoseGram(example_g, function_scenes, scenes) : "") +
                              kHint);
        }
      } else if (native) {
        // The draws of the LibTorch branch below, gathered without LibTorch.
        for (long f = 0; f < b; ++f) {
          const auto scene = static_cast<std::size_t>(rng.UniformInt(0, static_cast<long>(scenes.size()) - 1));
          function_scenes[static_cast<std::size_t>(f)] = scene;
          const auto indices = SampleIndices(packed[scene].size(0), points, rng);
          for (long i = 0; i < points; ++i) {
            std::memcpy(native_batch.data() + (f * points + i) * kPackedColumns,
                        native_rows[scene].data() + indices[static_cast<std::size_t>(i)] * kPackedColumns,
                        sizeof(float) * kPackedColumns);
          }
        }
        try {
          loss_value = native->LossAndGradients(native_batch.data(), static_cast<int>(b), static_cast<int>(points));
        } catch (const TrainingError& e) {
          throw TrainingError(where(done) + ": " + e.what() + kHint);
        }
      } else {
      std::vector<torch::Tensor> parts;
      for (long f = 0; f < b; ++f) {
        const auto scene = static_cast<std::size_t>(rng.UniformInt(0, static_cast<long>(scenes.size()) - 1));
        function_scenes[static_cast<std::size_t>(f)] = scene;
        auto indices = SampleIndices(packed[scene].size(0), points, rng);
        parts.push_back(packed[scene].index_select(0, torch::tensor(indices, torch::kLong)));
      }
      const auto batch = torch::stack(parts);  // [B, points, 15]
      const auto flat = batch.reshape({b * points, 15});
      const auto split = models::torch_impl::SplitResidual(
          network->Increments(flat.slice(1, 0, 6), flat.slice(1, 6, 8), flat.slice(1, 8, 9).reshape({-1}))
              .reshape({options.model.NumNetworks(), b, points, kStateDim}),
          options.model);
      const auto& g = split.bases;
      // FE + Res: the residual is trained jointly, α fitted on dx − g_res, predictions g_res + Σ α G.
      const auto& g_res = split.residual;
      const auto dx = batch.slice(2, 9, 15);
      if (is_fe) {
        const auto example_g = g.slice(2, 0, num_examples);
        torch::Tensor alpha;
        try {
          alpha = models::torch_impl::FitCoefficients(
              example_g,
              models::torch_impl::FitTargets(dx.slice(1, 0, num_examples),
                                             g_res.defined() ? g_res.slice(1, 0, num_examples) : torch::Tensor()),
              options.model.ridge_lambda);
        } catch (const c10::Error& e) {
          throw TrainingError(where(done) + ": the ridge solve for the coefficients failed (" + TorchMessage(e) +
                              "): " + DiagnoseGram(example_g, function_scenes, scenes) + kHint);
        }
        auto prediction = models::torch_impl::CombineBases(alpha, g.slice(2, num_examples, points));
        if (g_res.defined()) prediction = prediction + g_res.slice(1, num_examples, points);
        loss = OneStepLoss(prediction, dx.slice(1, num_examples, points), options.loss);
        loss_value = loss.item<double>();
        if (!std::isfinite(loss_value)) {
          throw TrainingError(where(done) + ": the training loss is " + FormatValue(loss_value) + ": " +
                              DiagnoseGram(example_g, function_scenes, scenes) + kHint);
        }
      } else {
        loss = OneStepLoss(g[0], dx, options.loss);
        loss_value = loss.item<double>();
        if (!std::isfinite(loss_value)) {
          throw TrainingError(where(done) + ": the training loss is " + FormatValue(loss_value) + kHint);
        }
      }
      }
      if (!native) {
        optimizer->zero_grad();
        loss.backward();
      }
      const double gradient_norm = native ? native->ClipGradients(options.grad_clip_norm)
                                          : torch::nn::utils::clip_grad_norm_(network->parameters(), options.grad_clip_norm);
      if (!std::isfinite(gradient_norm)) {
        throw TrainingError(where(done) + ": the gradient norm is " + FormatValue(gradient_norm) +
                            " (the loss was " + FormatValue(loss_value) + ")" + kHint);
      }
      if (native) {
        native->AdamStep();
      } else {
        optimizer->step();
      }
      loss_sum += loss_value;
      ++loss_count;
      if (done % options.eval_every == 0 || done == options.steps) {
        last_mse.clear();
        evaluate(&last_mse);
        if (best_set >= 0) {
          const double mse = last_mse[static_cast<std::size_t>(best_set)];
          if (std::isfinite(mse) && mse < best_mse) {
            save_best(done, last_mse);
            best_mse = mse;
            best_step = done;
          }
        }
        rows.push_back({done, wall_offset + elapsed(), loss_sum / static_cast<double>(loss_count), last_mse});
        loss_sum = 0.0;
        loss_count = 0;
        WriteMetrics(out_dir / "metrics.csv", eval_sets, rows);
      }
      if (done % options.checkpoint_every == 0 || done == options.steps) save(done, last_mse, loss_value);
      if (progress) progress->Update(done);
    }
    if (g_interrupted && step > start_step) save(step, last_mse, loss_value);  // keep the work done before Ctrl-C
  } catch (const c10::Error& e) {
    std::signal(SIGINT, previous_handler);
    throw TrainingError(where(step + 1) + ": LibTorch failed: " + TorchMessage(e) + kHint);
  } catch (...) {
    std::signal(SIGINT, previous_handler);
    throw;
  }
  std::signal(SIGINT, previous_handler);
  if (progress) progress->Finish();
  // A resumed run with no step left still gets its runtime model (checkpoints older than it).
  if (step > 0 && step == start_step) {
    WriteTrainingRuntimeModel(checkpoint_dir, models::torch_impl::Export(network), step, scenes, /*only_if_stale=*/true);
  }

  TrainSummary summary;
  summary.steps_done = step;
  summary.resumed_from_step = start_step;
  summary.optimizer_reset = optimizer_reset;
  summary.wall_seconds = elapsed();
  summary.steps_per_second = summary.wall_seconds > 0 ? static_cast<double>(step - start_step) / summary.wall_seconds : 0;
  summary.final_train_loss = loss_value;
  for (std::size_t i = 0; i < eval_sets.size() && i < last_mse.size(); ++i) {
    summary.final_mse.emplace_back(eval_sets[i].name, last_mse[i]);
  }
  summary.checkpoint_dir = checkpoint_dir.string();
  report_best(summary);
  if (g_interrupted) throw Error("training interrupted at step " + std::to_string(step) + "; checkpoint saved in " +
                                 checkpoint_dir.string() + " — rerun the same command to resume");
  return summary;
}

}  // namespace

TrainSummary Train(const TrainerOptions& options, const std::vector<SceneData>& scenes,
                   const std::vector<EvalSet>& eval_sets, const fs::path& out_dir, const TrainRunOptions& run) {
  try {
    return TrainOrThrowTorch(options, scenes, eval_sets, out_dir, run);
  } catch (const c10::Error& e) {
    // Outside the steps: loading the checkpoint or setting up the networks.
    throw TrainingError("training into " + out_dir.string() + ": LibTorch failed: " + TorchMessage(e));
  }
}

}  // namespace terrafe::train
