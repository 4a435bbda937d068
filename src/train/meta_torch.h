#pragma once
// Internal: the LibTorch pieces the ALPaCA and MAML trainers share. Included only by those
// two .cpp files (which include LibTorch anyway).
#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "meta_common.h"
#include "terrafe/core/file_io.h"
#include "terrafe/data/transition.h"
#include "terrafe/models/model_config.h"

namespace terrafe::train::meta {

inline torch::Tensor Activate(const torch::Tensor& x, models::Activation a) {
  switch (a) {
    case models::Activation::kRelu:
      return torch::relu(x);
    case models::Activation::kTanh:
      return torch::tanh(x);
    case models::Activation::kSilu:
      return x * torch::sigmoid(x);
  }
  return x;
}

// Rows [s (6, pose zeroed), u (2), dt, dx (6)].
inline torch::Tensor PackTransitions(const std::vector<data::Transition>& ts) {
  auto out = torch::empty({static_cast<long>(ts.size()), 15}, torch::kFloat32);
  auto a = out.accessor<float, 2>();
  for (std::size_t i = 0; i < ts.size(); ++i) {
    const auto& t = ts[i];
    const long r = static_cast<long>(i);
    for (int c = 0; c < 6; ++c) a[r][c] = c < 3 ? 0.0f : static_cast<float>(t.state[c]);
    a[r][6] = static_cast<float>(t.command[0]);
    a[r][7] = static_cast<float>(t.command[1]);
    a[r][8] = static_cast<float>(t.dt);
    for (int c = 0; c < 6; ++c) a[r][9 + c] = static_cast<float>(t.delta[c]);
  }
  return out;
}

// Dense layers widths[0] -> widths[1] -> ...: {weight [out, in], bias [out]} per layer, both
// U(−1/√in, 1/√in), drawn in layer order (weight, then bias), with gradients.
inline std::vector<std::pair<torch::Tensor, torch::Tensor>> UniformLayers(const std::vector<int>& widths) {
  std::vector<std::pair<torch::Tensor, torch::Tensor>> layers;
  for (std::size_t l = 0; l + 1 < widths.size(); ++l) {
    const double bound = 1.0 / std::sqrt(static_cast<double>(widths[l]));
    auto weight = torch::empty({widths[l + 1], widths[l]}).uniform_(-bound, bound).requires_grad_();
    auto bias = torch::empty({widths[l + 1]}).uniform_(-bound, bound).requires_grad_();
    layers.emplace_back(std::move(weight), std::move(bias));
  }
  return layers;
}

// What a meta-training run starts from.
struct RunStart {
  MetaTrainSummary summary;           // model and checkpoint_dir set; already_complete when done
  std::vector<torch::Tensor> packed;  // PackTransitions of every usable scene's training set
  std::array<double, 6> variance{};   // IncrementVariance of the usable scenes
};

// The shared start of TrainAlpaca/TrainMaml: when out_dir/checkpoint already holds this
// training, a summary marked complete (nothing else done). Otherwise writes
// train_config.json, sets the thread count and seed, and packs the scenes.
inline RunStart StartRun(const std::string& model, const std::string& manifest_name, const nlohmann::json& options,
                         long steps, int num_threads, std::uint64_t seed, const std::vector<const SceneData*>& usable,
                         const std::string& fingerprint, const std::filesystem::path& out_dir) {
  RunStart start;
  start.summary.model = model;
  const auto checkpoint_dir = out_dir / "checkpoint";
  start.summary.checkpoint_dir = checkpoint_dir.string();
  if (AlreadyTrained(checkpoint_dir, manifest_name, options, fingerprint)) {
    start.summary.already_complete = true;
    start.summary.steps_done = steps;
    return start;
  }
  std::filesystem::create_directories(out_dir);
  WriteFileAtomically(out_dir / "train_config.json", options.dump(2) + "\n");
  if (num_threads > 0) torch::set_num_threads(num_threads);
  torch::manual_seed(seed);
  for (const auto* s : usable) start.packed.push_back(PackTransitions(s->train));
  start.variance = IncrementVariance(usable);
  return start;
}

}  // namespace terrafe::train::meta
