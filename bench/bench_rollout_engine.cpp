// The rollout engine against a LibTorch-eager rollout of the same model, measured in
// the same run (repetitions interleaved, so that load changes hit both alike):
//   bench_rollout_engine [--samples 1000] [--horizon 100] [--reps 5] [--torch-reps 3]
//                        [--threads 0] [--model DIR] [--no-torch] [--openmp] [--variants]
// Prints median/min ms per K x T rollout batch, GFLOP/s (2·in·out per layer, sample,
// RK4 stage, basis and step) and the speed-up over LibTorch eager, per precision.
// The LibTorch baseline needs torch on this target's include path and link line; without
// it the program times the engine only.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "terrafe/control/rollout_engine.h"
#include "terrafe/control/rollout_engine_benchmark.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/train/checkpoint_io.h"

#if __has_include(<torch/torch.h>) && __has_include("torch_networks.h")
#define TERRAFE_BENCH_TORCH 1
#include "torch_networks.h"
#else
#define TERRAFE_BENCH_TORCH 0
#endif

namespace terrafe::control {
namespace {

struct Args {
  int samples = 1000;
  int horizon = 100;
  int reps = 5;
  int torch_reps = 3;
  int threads = 0;
  std::string model;
  bool torch = true;
  bool openmp = false;
  bool variants = false;  // also time the oneDNN input layer (fused_input_layer = false)
};

Args Parse(int argc, char** argv) {
  Args a;
  for (int i = 1; i < argc; ++i) {
    const std::string flag = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", flag.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (flag == "--samples")
      a.samples = std::stoi(next());
    else if (flag == "--horizon")
      a.horizon = std::stoi(next());
    else if (flag == "--reps")
      a.reps = std::stoi(next());
    else if (flag == "--torch-reps")
      a.torch_reps = std::stoi(next());
    else if (flag == "--threads")
      a.threads = std::stoi(next());
    else if (flag == "--model")
      a.model = next();
    else if (flag == "--no-torch")
      a.torch = false;
    else if (flag == "--openmp")
      a.openmp = true;
    else if (flag == "--variants")
      a.variants = true;
    else {
      std::fprintf(stderr, "unknown flag %s\n", flag.c_str());
      std::exit(2);
    }
  }
  return a;
}

#if TERRAFE_BENCH_TORCH
// What a LibTorch user writes: per step, all bases' RK4 increments as batched matmuls
// (BasisNetwork::Increments), Σ α_j G_j, and the body-frame composition as tensor ops.
class TorchEagerRollout {
 public:
  TorchEagerRollout(models::torch_impl::BasisNetwork net, const std::vector<double>& alpha) : net_(std::move(net)) {
    std::vector<float> a(alpha.begin(), alpha.end());
    alpha_ = torch::tensor(a).reshape({static_cast<long>(a.size()), 1, 1});
  }

  double RunMs(const StateArray& x0, const std::vector<float>& controls, int samples, int horizon, float dt,
               std::vector<float>& states) {
    torch::NoGradGuard no_grad;
    const auto start = std::chrono::steady_clock::now();
    const auto u_all = torch::from_blob(const_cast<float*>(controls.data()), {samples, horizon, 2});
    auto out = torch::from_blob(states.data(), {samples, horizon + 1, 6});
    std::vector<float> x0f(x0.begin(), x0.end());
    auto x = torch::tensor(x0f).unsqueeze(0).repeat({samples, 1});
    out.select(1, 0).copy_(x);
    const auto dts = torch::full({samples}, dt);
    for (int t = 0; t < horizon; ++t) {
      const auto u = u_all.select(1, t);
      const auto g = net_->Increments(x, u, dts);  // [k, K, 6]
      const auto dx = (alpha_ * g).sum(0);
      const auto psi = x.select(1, 2), c = torch::cos(psi), s = torch::sin(psi);
      const auto dpsi = dx.select(1, 2), cd = torch::cos(dpsi), sd = torch::sin(dpsi);
      const auto vx = x.select(1, 3) + dx.select(1, 3), vy = x.select(1, 4) + dx.select(1, 4);
      x = torch::stack({x.select(1, 0) + c * dx.select(1, 0) - s * dx.select(1, 1),
                        x.select(1, 1) + s * dx.select(1, 0) + c * dx.select(1, 1), psi + dpsi, cd * vx + sd * vy,
                        -sd * vx + cd * vy, x.select(1, 5) + dx.select(1, 5)},
                       1);
      out.select(1, t + 1).copy_(x);
    }
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  }

  models::torch_impl::BasisNetwork& net() { return net_; }

 private:
  models::torch_impl::BasisNetwork net_;
  torch::Tensor alpha_;
};
#endif

double LoadAverage() {
  double load = -1.0;
  if (FILE* f = std::fopen("/proc/loadavg", "r")) {
    if (std::fscanf(f, "%lf", &load) != 1) load = -1.0;
    std::fclose(f);
  }
  return load;
}

int Main(int argc, char** argv) {
  const Args args = Parse(argc, argv);
  std::optional<models::LoadedModel> loaded;
  if (!args.model.empty()) loaded.emplace(train::LoadCheckpoint(args.model));
  const models::ModelConfig config = loaded ? loaded->manifest.model : models::ModelConfig::PaperFunctionEncoder();
  const int k = config.num_bases;
  const std::vector<double> alpha(static_cast<std::size_t>(k),
                                  config.kind == models::ModelKind::kNeuralOde ? 1.0 : 1.0 / k);
#if TERRAFE_BENCH_TORCH
  std::optional<TorchEagerRollout> torch_rollout;
  models::BasisSet bases = [&] {
    if (loaded) return loaded->bases;
    torch::manual_seed(1);
    models::torch_impl::BasisNetwork net(config);
    return models::torch_impl::Export(net);
  }();
  if (args.torch) {
    models::torch_impl::BasisNetwork net(config);
    models::torch_impl::Import(bases, net);
    torch_rollout.emplace(net, alpha);
  }
#else
  const models::BasisSet bases = loaded ? loaded->bases : RandomBasisSet(config, 1);
  if (args.torch) std::printf("LibTorch baseline not built: torch is not on this target's include path\n");
#endif
  const std::vector<float> controls = RandomControlSequences(args.samples, args.horizon, 2);
  const StateArray x0 = {0.0, 0.0, 0.0, 1.0, 0.0, 0.0};
  const float dt = 0.1f;

  std::vector<std::unique_ptr<NeuralRolloutEngine>> engines;
  std::vector<RolloutTiming> timings;
  std::vector<std::pair<Precision, bool>> configs = {{Precision::kFp32, true}, {Precision::kBf16, true}};
  if (args.variants) configs.insert(configs.end(), {{Precision::kFp32, false}, {Precision::kBf16, false}});
  for (const auto& [p, fused] : configs) {
    RolloutEngineOptions options;
    options.precision = p;
    options.fused_input_layer = fused;
    options.num_threads = args.threads;
    options.max_samples = args.samples;
    options.threading = args.openmp ? Threading::kOneDnnOpenMp : Threading::kPartitionSamples;
    engines.push_back(std::make_unique<NeuralRolloutEngine>(bases, options));
    engines.back()->SetCoefficients(alpha);
    RolloutTiming t;
    t.label = "engine " + ToString(p) + (args.openmp ? " omp" : "") + (fused ? "" : " dnnl-in");
    t.gflop = engines.back()->MatmulFlops(args.samples, args.horizon) * 1e-9;
    t.implementation = engines.back()->implementation_info();
    timings.push_back(t);
  }
  const int threads = engines.front()->num_threads();
  std::printf("rollout batch K=%d T=%d k=%d hidden=[", args.samples, args.horizon, k);
  for (std::size_t i = 0; i < config.hidden.size(); ++i) std::printf("%s%d", i ? "," : "", config.hidden[i]);
  std::printf("] %s, %d threads, %.1f GFLOP per batch, load average %.2f at start\n",
              loaded ? args.model.c_str() : "random weights", threads, timings[0].gflop, LoadAverage());

  std::vector<float> states(static_cast<std::size_t>(args.samples) * (args.horizon + 1) * 6);
  std::vector<float> reference(states.size());
  for (auto& e : engines) e->Rollout(x0, controls, args.samples, args.horizon, dt, states);  // warm-up
#if TERRAFE_BENCH_TORCH
  RolloutTiming torch_fp32, torch_bf16;
  torch_fp32.label = "LibTorch eager fp32";
  torch_bf16.label = "LibTorch eager bf16";
  torch_fp32.gflop = torch_bf16.gflop = timings[0].gflop;
  if (torch_rollout) {
    torch::set_num_threads(threads);
    torch_rollout->RunMs(x0, controls, args.samples, std::min(args.horizon, 5), dt, reference);  // warm-up
  }
#endif
  // Interleaved repetitions: engine fp32, engine bf16, then (fewer) LibTorch rollouts.
  for (int r = 0; r < args.reps; ++r) {
    for (std::size_t e = 0; e < engines.size(); ++e) {
      const double cpu = ProcessCpuMs();
      const auto start = std::chrono::steady_clock::now();
      engines[e]->Rollout(x0, controls, args.samples, args.horizon, dt, states);
      timings[e].ms.push_back(
          std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
      timings[e].cpu_ms.push_back(ProcessCpuMs() - cpu);
    }
#if TERRAFE_BENCH_TORCH
    if (torch_rollout && r < args.torch_reps) {
      for (RolloutTiming* t : {&torch_fp32, &torch_bf16}) {
        torch_rollout->net()->set_bf16_matmuls(t == &torch_bf16);
        const double cpu = ProcessCpuMs();
        t->ms.push_back(torch_rollout->RunMs(x0, controls, args.samples, args.horizon, dt, reference));
        t->cpu_ms.push_back(ProcessCpuMs() - cpu);
      }
    }
#endif
  }
  for (auto& t : timings) {
    Summarize(t);
    std::printf("%s\n", FormatTiming(t).c_str());
  }
#if TERRAFE_BENCH_TORCH
  if (torch_rollout) {
    Summarize(torch_fp32);
    Summarize(torch_bf16);
    std::printf("%s\n%s\n", FormatTiming(torch_fp32).c_str(), FormatTiming(torch_bf16).c_str());
    std::printf(
        "speed-up over LibTorch eager fp32 (median/median): engine fp32 %.1fx, engine bf16 %.1fx; "
        "over LibTorch eager bf16: engine bf16 %.1fx\n",
        torch_fp32.median_ms / timings[0].median_ms, torch_fp32.median_ms / timings[1].median_ms,
        torch_bf16.median_ms / timings[1].median_ms);
    // Same model, same commands: the engine's fp32 rollout against LibTorch's.
    engines[0]->Rollout(x0, controls, args.samples, args.horizon, dt, states);
    torch_rollout->net()->set_bf16_matmuls(false);
    torch_rollout->RunMs(x0, controls, args.samples, args.horizon, dt, reference);
    double worst = 0.0;
    for (std::size_t i = 0; i < states.size(); ++i) worst = std::max(worst, double(std::abs(states[i] - reference[i])));
    std::printf("engine fp32 vs LibTorch fp32 rollout: max |difference| %.2e over all states\n", worst);
  }
#endif
  {
    // bf16 against fp32 on the same commands: divergence after the whole horizon.
    std::vector<float> bf16(states.size());
    engines[0]->Rollout(x0, controls, args.samples, args.horizon, dt, states);
    engines[1]->Rollout(x0, controls, args.samples, args.horizon, dt, bf16);
    const auto T = static_cast<std::size_t>(args.horizon);
    double max_pos = 0, mean_pos = 0, max_psi = 0, max_v = 0, path = 0;
    for (std::size_t s = 0; s < static_cast<std::size_t>(args.samples); ++s) {
      const std::size_t last = (s * (T + 1) + T) * 6;
      const double dp = std::hypot(bf16[last] - states[last], bf16[last + 1] - states[last + 1]);
      max_pos = std::max(max_pos, dp);
      mean_pos += dp / args.samples;
      max_psi = std::max(max_psi, double(std::abs(bf16[last + 2] - states[last + 2])));
      for (int m = 3; m < 6; ++m) max_v = std::max(max_v, double(std::abs(bf16[last + m] - states[last + m])));
      for (std::size_t t = 0; t < T; ++t) {
        const std::size_t i = (s * (T + 1) + t) * 6;
        path += std::hypot(states[i + 6] - states[i], states[i + 7] - states[i + 1]) / args.samples;
      }
    }
    std::printf(
        "bf16 vs fp32 after %d steps: position mean %.4f m, max %.4f m (mean fp32 path %.2f m); heading max "
        "%.5f rad; velocity max %.5f\n",
        args.horizon, mean_pos, max_pos, path, max_psi, max_v);
  }
  for (const auto& t : timings) std::printf("%s oneDNN: %s\n", t.label.c_str(), t.implementation.c_str());
  std::printf("load average %.2f at end\n", LoadAverage());
  return 0;
}

}  // namespace
}  // namespace terrafe::control

int main(int argc, char** argv) { return terrafe::control::Main(argc, argv); }
