// The C++ side of the Python parity tests (tests/python/test_parity.py): reads the inputs
// pytest wrote as raw little-endian arrays, computes every result the module exposes
// through the C++ API directly (no binding code), and writes them back the same way,
// so that pytest can demand bit-identical numbers.
//
// Usage: python_reference <model folder> <io folder>
//   io/dims.txt          n K T max_samples dt        (dt: the engine step, s)
//   io/states.f64 [n,6]  commands.f64 [n,2]  dt.f64 [n]  targets.f64 [n,6]  alpha.f64 [k]
//   io/x0.f64 [6]        controls.f32 [K,T,2]
// Writes io/predict.f64 [n,6], fit.f64 [k], rls.f64 [k], engine_dx.f32 [n,6],
//   rollout_fp32.f32 [K,T+1,6], rollout_reference.f32 [K,T+1,6],
//   rollout_bf16.f32 (only when this CPU offers a non-reference bf16 engine), sim.f64 [T,6],
//   and with io/controller.yaml: controller.f64 [T, 2 + k] (command, α of every step of a
//   closed loop on ice in forest_world(seed=3), the prior = alpha.f64).

#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <iostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "terrafe/adapt/coefficient_estimator.h"
#include "terrafe/adapt/least_squares.h"
#include "terrafe/control/rollout_engine.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/function_encoder.h"
#ifdef TERRAFE_PYTHON_HAS_RUNTIME_MODEL
#include "terrafe/models/runtime_model.h"
#endif
#include "terrafe/sim/simulator.h"
#ifdef TERRAFE_PYTHON_HAS_CONTROLLER
#include "terrafe/control/adaptive_controller.h"
#include "terrafe/control/controller_config.h"
#include "terrafe/sim/world.h"
#endif

namespace fs = std::filesystem;
using namespace terrafe;

namespace {

template <typename T>
std::vector<T> ReadRaw(const fs::path& path, std::size_t count) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path.string() + ": cannot open");
  std::vector<T> v(count);
  in.read(reinterpret_cast<char*>(v.data()), static_cast<std::streamsize>(count * sizeof(T)));
  if (in.gcount() != static_cast<std::streamsize>(count * sizeof(T))) {
    throw std::runtime_error(path.string() + ": expected " + std::to_string(count) + " values");
  }
  return v;
}

template <typename T>
void WriteRaw(const fs::path& path, const T* data, std::size_t count) {
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(data), static_cast<std::streamsize>(count * sizeof(T)));
  if (!out) throw std::runtime_error(path.string() + ": write failed");
}

struct Loaded {
  models::ModelConfig config;
  models::BasisSet bases;
};

Loaded Load(const fs::path& path) {
#ifdef TERRAFE_PYTHON_HAS_RUNTIME_MODEL
  auto model = models::LoadModel(path);
  return {model.manifest.model, std::move(model.bases)};
#else
  auto model = models::LoadCheckpoint(fs::exists(path / "manifest.json") ? path : path / "checkpoint");
  return {model.manifest.model, std::move(model.bases)};
#endif
}

}  // namespace

int main(int argc, char** argv) try {
  if (argc != 3) {
    std::cerr << "usage: python_reference <model folder> <io folder>\n";
    return 2;
  }
  const fs::path io = argv[2];
  long n = 0, num_samples = 0, horizon = 0, max_samples = 0;
  double step_dt = 0.0;
  std::ifstream dims(io / "dims.txt");
  if (!(dims >> n >> num_samples >> horizon >> max_samples >> step_dt)) throw std::runtime_error("bad dims.txt");

  const Loaded loaded = Load(argv[1]);
  const int k = loaded.bases.num_bases();
  const bool fe = loaded.config.kind == models::ModelKind::kFunctionEncoder;

  models::ModelBatch batch;
  const auto states = ReadRaw<double>(io / "states.f64", n * kStateDim);
  const auto commands = ReadRaw<double>(io / "commands.f64", n * kCommandDim);
  const auto dt = ReadRaw<double>(io / "dt.f64", n);
  const auto targets = ReadRaw<double>(io / "targets.f64", n * kStateDim);
  const auto alpha = ReadRaw<double>(io / "alpha.f64", k);
  batch.states = Eigen::Map<const models::StateBatch>(states.data(), n, kStateDim);
  batch.commands = Eigen::Map<const models::CommandBatch>(commands.data(), n, kCommandDim);
  batch.dt = Eigen::Map<const Eigen::VectorXd>(dt.data(), n);

  // Prediction through the model classes.
  models::StateBatch dx;
  if (fe) {
    models::FunctionEncoder encoder(loaded.bases);
    encoder.SetCoefficients(Eigen::Map<const Eigen::VectorXd>(alpha.data(), k));
    dx = encoder.Predict(batch);
  } else {
    dx = models::NeuralOde(loaded.bases).Predict(batch);
  }
  WriteRaw(io / "predict.f64", dx.data(), dx.size());

  // Coefficient fits on the same transitions.
  std::vector<data::Transition> transitions(n);
  for (long i = 0; i < n; ++i) {
    for (int c = 0; c < kStateDim; ++c) {
      transitions[i].state[c] = states[i * kStateDim + c];
      transitions[i].delta[c] = targets[i * kStateDim + c];
    }
    transitions[i].command = {commands[i * kCommandDim], commands[i * kCommandDim + 1]};
    transitions[i].dt = dt[i];
  }
  const auto samples = adapt::MakeSamples(loaded.bases, transitions);
  const auto fit = adapt::BatchRidge(samples, loaded.bases.config().ridge_lambda);
  WriteRaw(io / "fit.f64", fit.coefficients.data(), fit.coefficients.size());
  adapt::RecursiveLs rls(k, 0.98, 1e-3);
  for (const auto& s : samples) rls.Add(s.basis, s.target);
  const Eigen::VectorXd rls_alpha = rls.Solve();
  WriteRaw(io / "rls.f64", rls_alpha.data(), rls_alpha.size());

  // The engine: one-step increments and rollouts.
  const auto x0_values = ReadRaw<double>(io / "x0.f64", kStateDim);
  StateArray x0{};
  std::copy(x0_values.begin(), x0_values.end(), x0.begin());
  const auto controls = ReadRaw<float>(io / "controls.f32", num_samples * horizon * kCommandDim);
  const std::size_t state_count = num_samples * (horizon + 1) * kStateDim;
  std::vector<float> rollout(state_count);
  control::RolloutEngineOptions options;
  options.num_threads = 1;
  options.max_samples = static_cast<int>(max_samples);
  {
    control::NeuralRolloutEngine engine(loaded.bases, options);
    engine.SetCoefficients(alpha);
    std::vector<float> s(states.begin(), states.end()), u(commands.begin(), commands.end()), out(n * kStateDim);
    engine.PredictIncrements(s, u, static_cast<int>(n), static_cast<float>(step_dt), out);
    WriteRaw(io / "engine_dx.f32", out.data(), out.size());
    engine.Rollout(x0, controls, static_cast<int>(num_samples), static_cast<int>(horizon), static_cast<float>(step_dt),
                   rollout);
    WriteRaw(io / "rollout_fp32.f32", rollout.data(), rollout.size());
  }
  try {
    options.precision = control::Precision::kBf16;
    control::NeuralRolloutEngine engine(loaded.bases, options);
    engine.SetCoefficients(alpha);
    engine.Rollout(x0, controls, static_cast<int>(num_samples), static_cast<int>(horizon), static_cast<float>(step_dt),
                   rollout);
    WriteRaw(io / "rollout_bf16.f32", rollout.data(), rollout.size());
  } catch (const std::exception& e) {
    std::cerr << "bf16 engine unavailable here: " << e.what() << "\n";
  }
  control::ReferenceNeuralRollout reference(loaded.bases);
  reference.SetCoefficients(alpha);
  reference.Rollout(x0, controls, static_cast<int>(num_samples), static_cast<int>(horizon), static_cast<float>(step_dt),
                    rollout);
  WriteRaw(io / "rollout_reference.f32", rollout.data(), rollout.size());

  // The simulator on ice driven by sample 0's controls, one state per control step.
  sim::Simulator simulator(sim::SimulatorOptions{}, sim::SceneTerrain("scene1"), "scene1");
  simulator.Reset(State::FromArray(x0));
  std::vector<double> trajectory;
  for (long t = 0; t < horizon; ++t) {
    simulator.Step({controls[t * kCommandDim], controls[t * kCommandDim + 1]}, step_dt);
    const auto s = simulator.state().ToArray();
    trajectory.insert(trajectory.end(), s.begin(), s.end());
  }
  WriteRaw(io / "sim.f64", trajectory.data(), trajectory.size());

#ifdef TERRAFE_PYTHON_HAS_CONTROLLER
  if (fs::exists(io / "controller.yaml")) {
    std::ifstream yaml_file(io / "controller.yaml");
    const std::string yaml((std::istreambuf_iterator<char>(yaml_file)), std::istreambuf_iterator<char>());
    const auto config = control::ParseControllerConfig(yaml, "<config_yaml>");
    control::AdaptiveController controller(std::make_shared<const models::BasisSet>(loaded.bases), config,
                                           fe ? Eigen::Map<const Eigen::VectorXd>(alpha.data(), k) : Eigen::VectorXd());
    sim::ForestOptions forest;
    forest.seed = 3;
    auto world = std::make_shared<const sim::World>(sim::MakeForestWorld(forest, sim::TerrainMap::Uniform("scene1")));
    controller.SetScene({.waypoints = world->waypoints(), .trees = world->trees()});
    sim::Simulator closed_loop(sim::SimulatorOptions{}, world);
    closed_loop.Reset(State{});
    std::vector<double> rows;
    for (long t = 0; t < horizon; ++t) {
      controller.SetNextWaypoint(closed_loop.next_waypoint());
      const auto& step = controller.Step({closed_loop.state().ToArray(), 0}, closed_loop.time());
      rows.insert(rows.end(), step.command.begin(), step.command.end());
      for (int j = 0; j < k; ++j) rows.push_back(fe ? step.coefficients[j] : 1.0);
      closed_loop.Step(Command::FromArray(step.command), config.mppi.dt_s);
    }
    WriteRaw(io / "controller.f64", rows.data(), rows.size());
  }
#endif
  return 0;
} catch (const std::exception& e) {
  std::cerr << "python_reference: " << e.what() << "\n";
  return 1;
}
