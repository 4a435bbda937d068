// Options, records and shared helpers of the ALPaCA and MAML trainers (no LibTorch here).
#include <cmath>
#include <sstream>

#include "meta_common.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/models/checkpoint.h"

namespace terrafe::train {
namespace {

void CheckHidden(OptionsChecker& check, const std::vector<int>& hidden) {
  check.Require(hidden.size() <= static_cast<std::size_t>(models::ModelConfig::kMaxHiddenLayers), "hidden",
                hidden.size(), "at most 8 hidden layers");
  for (int w : hidden) check.Require(w >= 1 && w <= models::ModelConfig::kMaxWidth, "hidden", w, "widths in [1, 4096]");
}

void CheckCommon(OptionsChecker& check, int steps, double lr, double clip, int functions, int log_every,
                 int threads) {
  check.Require(steps >= 1, "steps", steps, "must be >= 1");
  check.Require(lr > 0 && lr < 1, "learning_rate", lr, "must be in (0, 1)");
  check.Require(clip > 0, "grad_clip_norm", clip, "must be > 0");
  check.Require(functions >= 1, "functions_per_batch", functions, "must be >= 1");
  check.Require(log_every >= 1, "log_every", log_every, "must be >= 1");
  check.Require(threads >= 0, "num_threads", threads, "must be >= 0 (0 = all cores)");
}

template <typename T>
void Get(const nlohmann::json& value, const std::string& key, T* out) {
  try {
    *out = value.get<T>();
  } catch (const nlohmann::json::exception&) {
    throw std::invalid_argument("meta-trainer option '" + key + "' = " + value.dump() + ": wrong type");
  }
}

}  // namespace

bool AlpacaTrainerOptions::IsValid(std::string* error) const {
  OptionsChecker check("AlpacaTrainerOptions");
  CheckHidden(check, hidden);
  CheckCommon(check, steps, learning_rate, grad_clip_norm, functions_per_batch, log_every, num_threads);
  check.Require(feature_dim >= 1 && feature_dim <= 512, "feature_dim", feature_dim,
                "must be in [1, 512]");
  check.Require(max_context >= 0, "max_context", max_context, "must be >= 0");
  check.Require(query_points >= 1, "query_points", query_points, "must be >= 1");
  return check.Finish(error);
}

void to_json(nlohmann::json& j, const AlpacaTrainerOptions& o) {
  j = nlohmann::json{{"hidden", o.hidden},
                     {"activation", models::ToString(o.activation)},
                     {"feature_dim", o.feature_dim},
                     {"steps", o.steps},
                     {"learning_rate", o.learning_rate},
                     {"grad_clip_norm", o.grad_clip_norm},
                     {"functions_per_batch", o.functions_per_batch},
                     {"max_context", o.max_context},
                     {"query_points", o.query_points},
                     {"log_every", o.log_every},
                     {"seed", o.seed},
                     {"num_threads", o.num_threads}};
}

void from_json(const nlohmann::json& j, AlpacaTrainerOptions& o) {
  if (!j.is_object()) throw std::invalid_argument("ALPaCA trainer options must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "hidden") Get(value, key, &o.hidden);
    else if (key == "activation") {
      std::string name;
      Get(value, key, &name);
      o.activation = models::ParseActivation(name);
    } else if (key == "feature_dim") Get(value, key, &o.feature_dim);
    else if (key == "steps") Get(value, key, &o.steps);
    else if (key == "learning_rate") Get(value, key, &o.learning_rate);
    else if (key == "grad_clip_norm") Get(value, key, &o.grad_clip_norm);
    else if (key == "functions_per_batch") Get(value, key, &o.functions_per_batch);
    else if (key == "max_context") Get(value, key, &o.max_context);
    else if (key == "query_points") Get(value, key, &o.query_points);
    else if (key == "log_every") Get(value, key, &o.log_every);
    else if (key == "seed") Get(value, key, &o.seed);
    else if (key == "num_threads") Get(value, key, &o.num_threads);
    else throw std::invalid_argument("unknown ALPaCA trainer option '" + key + "'");
  }
}

bool MamlTrainerOptions::IsValid(std::string* error) const {
  OptionsChecker check("MamlTrainerOptions");
  CheckHidden(check, hidden);
  CheckCommon(check, steps, learning_rate, grad_clip_norm, functions_per_batch, log_every, num_threads);
  check.Require(window >= 1, "window", window, "must be >= 1");
  check.Require(query_points >= 1, "query_points", query_points, "must be >= 1");
  check.Require(inner_steps >= 1 && inner_steps <= 50, "inner_steps", inner_steps, "must be in [1, 50]");
  check.Require(inner_lr > 0 && std::isfinite(inner_lr), "inner_lr", inner_lr, "must be > 0");
  return check.Finish(error);
}

void to_json(nlohmann::json& j, const MamlTrainerOptions& o) {
  j = nlohmann::json{{"hidden", o.hidden},
                     {"activation", models::ToString(o.activation)},
                     {"integrator", models::ToString(o.integrator)},
                     {"steps", o.steps},
                     {"learning_rate", o.learning_rate},
                     {"grad_clip_norm", o.grad_clip_norm},
                     {"functions_per_batch", o.functions_per_batch},
                     {"window", o.window},
                     {"query_points", o.query_points},
                     {"inner_steps", o.inner_steps},
                     {"inner_lr", o.inner_lr},
                     {"first_order", o.first_order},
                     {"log_every", o.log_every},
                     {"seed", o.seed},
                     {"num_threads", o.num_threads}};
}

void from_json(const nlohmann::json& j, MamlTrainerOptions& o) {
  if (!j.is_object()) throw std::invalid_argument("MAML trainer options must be a JSON object");
  for (const auto& [key, value] : j.items()) {
    if (key == "hidden") Get(value, key, &o.hidden);
    else if (key == "activation" || key == "integrator") {
      std::string name;
      Get(value, key, &name);
      if (key == "activation") o.activation = models::ParseActivation(name);
      else o.integrator = models::ParseIntegrator(name);
    } else if (key == "steps") Get(value, key, &o.steps);
    else if (key == "learning_rate") Get(value, key, &o.learning_rate);
    else if (key == "grad_clip_norm") Get(value, key, &o.grad_clip_norm);
    else if (key == "functions_per_batch") Get(value, key, &o.functions_per_batch);
    else if (key == "window") Get(value, key, &o.window);
    else if (key == "query_points") Get(value, key, &o.query_points);
    else if (key == "inner_steps") Get(value, key, &o.inner_steps);
    else if (key == "inner_lr") Get(value, key, &o.inner_lr);
    else if (key == "first_order") Get(value, key, &o.first_order);
    else if (key == "log_every") Get(value, key, &o.log_every);
    else if (key == "seed") Get(value, key, &o.seed);
    else if (key == "num_threads") Get(value, key, &o.num_threads);
    else throw std::invalid_argument("unknown MAML trainer option '" + key + "'");
  }
}

std::string MetaTrainSummary::BriefReport() const {
  std::ostringstream out;
  if (already_complete) {
    out << "nothing to train: " << checkpoint_dir << " already holds this " << model << " training (" << steps_done
        << " steps)";
    return out.str();
  }
  out << "meta-trained " << model << " for " << steps_done << " steps in " << wall_seconds << " s; train loss "
      << first_loss << " (first " << "interval) -> " << final_loss << " (last); checkpoint " << checkpoint_dir;
  return out.str();
}

namespace meta {

void WriteLossMetrics(const std::filesystem::path& path, const std::vector<LossRow>& rows) {
  std::ostringstream out;
  out.precision(9);
  out << "step,wall_s,train_loss\n";
  for (const auto& r : rows) out << r.step << "," << r.wall_s << "," << r.loss << "\n";
  WriteFileAtomically(path, out.str());
}

std::vector<const SceneData*> UsableScenes(const std::vector<SceneData>& scenes, std::size_t min_transitions,
                                           const std::string& who) {
  std::vector<const SceneData*> out;
  std::string small;
  for (const auto& s : scenes) {
    for (std::size_t i = 0; i < s.train.size(); ++i) {
      const auto& t = s.train[i];
      bool ok = std::isfinite(t.dt) && t.dt > 0 && std::isfinite(t.command[0]) && std::isfinite(t.command[1]);
      for (int c = 0; c < 6; ++c) ok = ok && std::isfinite(t.state[c]) && std::isfinite(t.delta[c]);
      if (!ok) {
        throw TrainingError(who + ": training data of scene '" + s.scene + "', transition " + std::to_string(i) +
                            " is not finite; training stopped before step 1");
      }
    }
    if (s.train.size() >= min_transitions) {
      out.push_back(&s);
    } else {
      small += (small.empty() ? "" : ", ") + s.scene + " (" + std::to_string(s.train.size()) + ")";
    }
  }
  if (out.empty()) {
    throw TrainingError(who + ": no training scene has the " + std::to_string(min_transitions) +
                        " transitions one function needs" + (small.empty() ? std::string() : ": " + small));
  }
  return out;
}

bool AlreadyTrained(const std::filesystem::path& checkpoint_dir, const std::string& manifest_name,
                    const nlohmann::json& options, const std::string& fingerprint) {
  const auto path = checkpoint_dir / manifest_name;
  if (!std::filesystem::exists(path)) {
    for (const char* other : {"alpaca.json", "maml.json", "manifest.json", "model.json"}) {
      if (other != manifest_name && std::filesystem::exists(checkpoint_dir / other)) {
        throw models::CheckpointError(checkpoint_dir.string() + ": already holds another model (" + other +
                                      "); train into a new --out");
      }
    }
    return false;
  }
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(ReadFile(path));
  } catch (const std::exception& e) {
    throw models::CheckpointError(path.string() + ": unreadable (" + e.what() + "); train into a new --out");
  }
  nlohmann::json recorded = json.value("training", nlohmann::json::object());
  nlohmann::json requested = options;
  recorded.erase("num_threads");
  requested.erase("num_threads");
  if (recorded != requested || json.value("data_fingerprint", std::string()) != fingerprint) {
    throw models::CheckpointError(checkpoint_dir.string() +
                                  ": holds a model trained with other options or data; train into a new --out");
  }
  return true;
}

std::array<double, 6> IncrementVariance(const std::vector<const SceneData*>& scenes) {
  std::array<double, 6> sum{}, sq{};
  double n = 0;
  for (const auto* s : scenes) {
    for (const auto& t : s->train) {
      for (int c = 0; c < 6; ++c) {
        sum[c] += t.delta[c];
        sq[c] += t.delta[c] * t.delta[c];
      }
      n += 1;
    }
  }
  std::array<double, 6> var{};
  for (int c = 0; c < 6; ++c) var[c] = std::max(1e-12, sq[c] / n - (sum[c] / n) * (sum[c] / n));
  return var;
}

}  // namespace meta
}  // namespace terrafe::train
