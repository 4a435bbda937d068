// The LibTorch training loop (the only LibTorch translation unit of train/).
#include "terrafe/train/trainer.h"

#include <atomic>
#if defined(__GLIBC__)
#include <malloc.h>
#endif
#include <chrono>
#include <csignal>
#include <cstdio>
#include <regex>
#include <sstream>

#include <nlohmann/json.hpp>

#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"
#include "terrafe/core/progress.h"
#include "terrafe/core/rng.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"
#include "terrafe/train/evaluate.h"
#include "terrafe/train/metrics_csv.h"
#include "torch_networks.h"

namespace terrafe::train {
namespace fs = std::filesystem;
using models::torch_impl::BasisNetwork;

bool TrainerOptions::IsValid(std::string* error) const {
  OptionsChecker check("TrainerOptions");
  std::string model_error;
  check.Require(model.IsValid(&model_error), "model", "{...}", model_error);
  check.Require(steps >= 1, "steps", steps, "must be >= 1");
  check.Require(learning_rate > 0 && learning_rate < 1, "learning_rate", learning_rate, "must be in (0, 1)");
  check.Require(grad_clip_norm > 0, "grad_clip_norm", grad_clip_norm, "must be > 0");
  check.Require(functions_per_batch >= 1, "functions_per_batch", functions_per_batch, "must be >= 1");
  check.Require(example_points >= 1, "example_points", example_points, "must be >= 1");
  check.Require(query_points >= 1, "query_points", query_points, "must be >= 1");
  check.Require(eval_every >= 1, "eval_every", eval_every, "must be >= 1");
  check.Require(checkpoint_every >= 1, "checkpoint_every", checkpoint_every, "must be >= 1");
  check.Require(eval_examples >= 1, "eval_examples", eval_examples, "must be >= 1");
  check.Require(eval_max_queries >= 0, "eval_max_queries", eval_max_queries, "must be >= 0");
  check.Require(num_threads >= 0, "num_threads", num_threads, "must be >= 0 (0 = all cores)");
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
}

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
    else throw std::invalid_argument("unknown trainer option '" + key + "'");
  }
}

std::string TrainSummary::BriefReport() const {
  std::ostringstream out;
  out << "trained " << steps_done << " steps";
  if (resumed_from_step > 0) out << " (resumed from step " << resumed_from_step << ")";
  out << " in " << FormatDuration(wall_seconds) << " (" << steps_per_second << " steps/s); final train loss "
      << final_train_loss;
  for (const auto& [name, mse] : final_mse) out << "; " << name << " MSE " << mse;
  out << "; checkpoint " << checkpoint_dir;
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

}  // namespace

TrainSummary Train(const TrainerOptions& options, const std::vector<SceneData>& scenes,
                   const std::vector<EvalSet>& eval_sets, const fs::path& out_dir, bool show_progress) {
  Validate(options);
  if (scenes.empty()) throw std::invalid_argument("training needs at least one scene");
  for (const auto& scene : scenes) {
    if (scene.train.size() < 2) {
      throw std::invalid_argument("scene '" + scene.scene + "' has " + std::to_string(scene.train.size()) +
                                  " training transitions; at least 2 are needed");
    }
  }
  const bool is_fe = options.model.kind == models::ModelKind::kFunctionEncoder;
  if (options.num_threads > 0) torch::set_num_threads(options.num_threads);
  KeepFreedMemoryInTheHeap();
  const fs::path checkpoint_dir = out_dir / "checkpoint";
  fs::create_directories(out_dir);
  const std::string fingerprint = FingerprintData(scenes);
  const nlohmann::json options_json = options;
  WriteFileAtomically(out_dir / "train_config.json", options_json.dump(2) + "\n");

  torch::manual_seed(options.seed);
  BasisNetwork network(options.model);
  network->set_bf16_matmuls(options.bf16_matmuls);
  torch::optim::Adam optimizer(network->parameters(), torch::optim::AdamOptions(options.learning_rate));
  long start_step = 0;
  std::vector<MetricsRow> rows;
  if (fs::exists(checkpoint_dir / "manifest.json")) {
    const auto manifest = models::ReadManifest(checkpoint_dir);
    models::CheckCompatible(manifest, options.model);
    if (manifest.data_fingerprint != fingerprint) {
      throw models::CheckpointError(checkpoint_dir.string() +
                                    ": was trained on different data (fingerprint " + manifest.data_fingerprint +
                                    ", now " + fingerprint + "); use a new --out directory");
    }
    {
      // Copy into the existing parameters: the optimizer holds references to them.
      const auto loaded = models::torch_impl::LoadNetwork(checkpoint_dir, manifest);
      torch::NoGradGuard no_grad;
      auto target = network->parameters();
      const auto source = loaded->parameters();
      for (std::size_t i = 0; i < target.size(); ++i) target[i].copy_(source[i]);
    }
    const std::string optimizer_file = manifest.resume.value("optimizer_file", std::string());
    if (!optimizer_file.empty() && fs::exists(checkpoint_dir / optimizer_file)) {
      torch::load(optimizer, (checkpoint_dir / optimizer_file).string());
    }
    start_step = manifest.step;
    rows = ReadMetrics(out_dir / "metrics.csv", start_step, eval_sets.size());
  }

  std::vector<torch::Tensor> packed;
  for (const auto& scene : scenes) packed.push_back(PackTransitions(scene.train));
  const long num_examples = is_fe ? options.example_points : 0;
  const long points = options.example_points + options.query_points;
  const long b = options.functions_per_batch;

  auto evaluate = [&](std::vector<double>* mse) {
    const models::BasisSet exported = models::torch_impl::Export(network);
    for (std::size_t i = 0; i < eval_sets.size(); ++i) {
      OneStepOptions eval_options;
      eval_options.num_examples = options.eval_examples;
      eval_options.max_queries = options.eval_max_queries;
      eval_options.seed = options.seed * 1000003ULL + i;
      mse->push_back(EvaluateOneStep(exported, eval_sets[i].transitions, eval_options).mse);
    }
  };
  auto save = [&](long step, const std::vector<double>& last_mse) {
    models::CheckpointManifest manifest;
    manifest.step = step;
    manifest.training = options_json;
    manifest.data_fingerprint = fingerprint;
    for (std::size_t i = 0; i < eval_sets.size() && i < last_mse.size(); ++i) {
      manifest.metrics["mse_" + eval_sets[i].name] = last_mse[i];
    }
    fs::create_directories(checkpoint_dir);
    const std::string optimizer_file = "optimizer-" + std::to_string(step) + ".pt";
    torch::save(optimizer, (checkpoint_dir / optimizer_file).string());
    manifest.resume["optimizer_file"] = optimizer_file;
    models::torch_impl::SaveCheckpoint(checkpoint_dir, network, manifest);
    WriteTrainingRuntimeModel(checkpoint_dir, models::torch_impl::Export(network), step, scenes);
    static const std::regex kOptimizerPattern(R"(optimizer-\d+\.pt)");
    for (const auto& entry : fs::directory_iterator(checkpoint_dir)) {
      const auto name = entry.path().filename().string();
      if (name != optimizer_file && std::regex_match(name, kOptimizerPattern)) fs::remove(entry.path());
    }
  };

  g_interrupted = false;
  auto previous_handler = std::signal(SIGINT, HandleInterrupt);
  const auto start = std::chrono::steady_clock::now();
  const double wall_offset = rows.empty() ? 0.0 : rows.back().wall_s;
  auto elapsed = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  std::unique_ptr<ProgressBar> progress;
  if (show_progress) {
    progress = std::make_unique<ProgressBar>("train " + models::ToString(options.model.kind), options.steps);
    progress->Update(start_step);
  }
  double loss_value = 0.0, loss_sum = 0.0;
  long loss_count = 0;
  std::vector<double> last_mse;
  long step = start_step;
  for (; step < options.steps && !g_interrupted; ++step) {
    // Stateless per-step sampling: a resumed run draws exactly the batches it would have.
    Rng rng = Rng(options.seed).Fork(static_cast<std::uint64_t>(step) + 1);
    std::vector<torch::Tensor> parts;
    for (long f = 0; f < b; ++f) {
      const auto scene = static_cast<std::size_t>(rng.UniformInt(0, static_cast<long>(scenes.size()) - 1));
      auto indices = SampleIndices(packed[scene].size(0), points, rng);
      parts.push_back(packed[scene].index_select(0, torch::tensor(indices, torch::kLong)));
    }
    const auto batch = torch::stack(parts);  // [B, points, 15]
    const auto flat = batch.reshape({b * points, 15});
    const auto g = network->Increments(flat.slice(1, 0, 6), flat.slice(1, 6, 8), flat.slice(1, 8, 9).reshape({-1}))
                       .reshape({options.model.num_bases, b, points, kStateDim});
    const auto dx = batch.slice(2, 9, 15);
    torch::Tensor loss;
    if (is_fe) {
      const auto alpha = models::torch_impl::FitCoefficients(g.slice(2, 0, num_examples),
                                                             dx.slice(1, 0, num_examples), options.model.ridge_lambda);
      const auto prediction = models::torch_impl::CombineBases(alpha, g.slice(2, num_examples, points));
      loss = torch::mse_loss(prediction, dx.slice(1, num_examples, points));
    } else {
      loss = torch::mse_loss(g[0], dx);
    }
    optimizer.zero_grad();
    loss.backward();
    torch::nn::utils::clip_grad_norm_(network->parameters(), options.grad_clip_norm);
    optimizer.step();
    loss_value = loss.item<double>();
    loss_sum += loss_value;
    ++loss_count;
    const long done = step + 1;
    if (done % options.eval_every == 0 || done == options.steps) {
      last_mse.clear();
      evaluate(&last_mse);
      rows.push_back({done, wall_offset + elapsed(), loss_sum / static_cast<double>(loss_count), last_mse});
      loss_sum = 0.0;
      loss_count = 0;
      WriteMetrics(out_dir / "metrics.csv", eval_sets, rows);
    }
    if (done % options.checkpoint_every == 0 || done == options.steps) save(done, last_mse);
    if (progress) progress->Update(done);
  }
  if (g_interrupted && step > start_step) save(step, last_mse);  // keep the work done before Ctrl-C
  std::signal(SIGINT, previous_handler);
  if (progress) progress->Finish();
  // A resumed run with no step left still gets its runtime model (checkpoints older than it).
  if (step > 0 && step == start_step) {
    WriteTrainingRuntimeModel(checkpoint_dir, models::torch_impl::Export(network), step, scenes, /*only_if_stale=*/true);
  }

  TrainSummary summary;
  summary.steps_done = step;
  summary.resumed_from_step = start_step;
  summary.wall_seconds = elapsed();
  summary.steps_per_second = summary.wall_seconds > 0 ? static_cast<double>(step - start_step) / summary.wall_seconds : 0;
  summary.final_train_loss = loss_value;
  for (std::size_t i = 0; i < eval_sets.size() && i < last_mse.size(); ++i) {
    summary.final_mse.emplace_back(eval_sets[i].name, last_mse[i]);
  }
  summary.checkpoint_dir = checkpoint_dir.string();
  if (g_interrupted) throw Error("training interrupted at step " + std::to_string(step) + "; checkpoint saved in " +
                                 checkpoint_dir.string() + " — rerun the same command to resume");
  return summary;
}

}  // namespace terrafe::train
