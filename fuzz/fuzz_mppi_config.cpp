// libFuzzer harness: the controller's JSON configs, as `navigate --mppi FILE` and
// `--critics FILE` read them: MppiOptions (control/mppi.h, from_json) and the critic list
// (control/critics.h, CriticSet::FromJson). An input holding a "critics" key is a critic
// config, any other input an MppiOptions object.
//
// An accepted config is then run: a controller (the unicycle model, a small scene with
// two trees and two waypoints) plans two steps. Only small problems are run (K·T and the
// iterations bounded, grids no finer than 2 cm) unless TERRAFE_FUZZ_PENDING_CHECKS is
// defined: issue 12 items 16 and 17 (bounded iterations, memory computed and refused
// before allocating) are fixed on other branches.
//
// Properties checked beyond "no crash, no sanitizer report":
//  - a bad config is rejected with terrafe::Error (OptionsError), never another exception
//    (nlohmann's own type errors, which name no key, no longer escape MppiOptions);
//  - MppiOptions survives to_json -> from_json unchanged, CriticSet::ToJson -> FromJson too;
//  - Step() emits a finite command within the control bounds and the rate bounds (what
//    mppi.h promises, whatever the critics return).

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "fuzz_check.h"
#include "terrafe/control/critics.h"
#include "terrafe/control/mppi.h"
#include "terrafe/control/rollout_models.h"
#include "terrafe/core/error.h"

namespace {

using namespace terrafe;
using nlohmann::json;

control::PlanningScene Scene() {
  control::PlanningScene scene;
  scene.waypoints = {{4.0, 0.0, 1.0}, {8.0, 3.0, 1.0}};
  scene.trees = {{2.5, 0.8, 0.3}, {6.0, 1.0, 0.4}};
  return scene;
}

// Small enough to plan in well under a millisecond.
bool SmallProblem(const control::MppiOptions& o) {
#ifdef TERRAFE_FUZZ_PENDING_CHECKS
  const long limit_iterations = 1000;
#else
  const long limit_iterations = 4;
#endif
  return o.num_samples <= 64 && o.horizon <= 32 && o.num_iterations <= limit_iterations &&
         o.savgol_window <= 31;
}

// No grid finer than 2 cm (a grid size is not bounded today, issue 12 item 17).
bool CoarseGrids(const control::CriticSet& critics) {
#ifdef TERRAFE_FUZZ_PENDING_CHECKS
  (void)critics;
  return true;
#else
  for (std::size_t i = 0; i < critics.size(); ++i) {
    const json config = critics.critic(i).ToJson();  // named: items() must not outlive it
    for (const auto& [key, value] : config.items()) {
      if (key.ends_with("resolution_m") && value.get<double>() < 0.02) return false;
    }
  }
  return true;
#endif
}

void Plan(const control::MppiOptions& options, control::CriticSet critics) {
  control::UnicycleRollout model;
  control::Mppi mppi(options, &model, std::move(critics));
  mppi.SetScene(Scene());
  StateArray state = {0.0, 0.0, 0.1, 0.5, 0.0, 0.0};
  CommandArray previous = {0.0, 0.0};
  const double tolerance = 1e-9;
  for (int step = 0; step < 2; ++step) {
    const control::MppiStepInfo info = mppi.Step(state);
    const double v = info.command[kVCmd], w = info.command[kWCmd];
    FUZZ_CHECK(std::isfinite(v) && std::isfinite(w), "step %d: command (%g, %g)", step, v, w);
    FUZZ_CHECK(v >= options.v_min_mps - tolerance && v <= options.v_max_mps + tolerance &&
                   std::abs(w) <= options.w_max_radps + tolerance,
               "step %d: command (%g, %g) outside the control bounds", step, v, w);
    FUZZ_CHECK(std::abs(v - previous[kVCmd]) <= options.v_rate_max_mps2 * options.dt_s * (1 + tolerance) + tolerance &&
                   std::abs(w - previous[kWCmd]) <= options.w_rate_max_radps2 * options.dt_s * (1 + tolerance) + tolerance,
               "step %d: command (%g, %g) after (%g, %g) breaks the rate bounds", step, v, w, previous[kVCmd],
               previous[kWCmd]);
    previous = info.command;
    state[kVx] = v;
    state[kWz] = w;
  }
}

void FuzzMppiOptions(const json& config) {
  control::MppiOptions options;
  try {
    control::from_json(config, options);
  } catch (const Error&) {
    return;  // a clean rejection (a wrong type names its key: control/mppi.cpp ReadField)
  }
  json written;
  control::to_json(written, options);
  control::MppiOptions again;
  control::from_json(written, again);
  json rewritten;
  control::to_json(rewritten, again);
  FUZZ_CHECK(rewritten == written, "MppiOptions changed in a round trip: %s", written.dump().c_str());

  std::string error;
  if (!options.IsValid(&error)) return;
  if (!SmallProblem(options)) return;
  Plan(options, control::CriticSet::FromJson(control::CriticSet::DefaultConfig()));
}

void FuzzCritics(const json& config) {
  control::CriticSet critics;
  try {
    critics = control::CriticSet::FromJson(config);
  } catch (const Error&) {
    return;  // a clean rejection
  }
  const json written = critics.ToJson();
  FUZZ_CHECK(control::CriticSet::FromJson(written).ToJson() == written, "critics changed in a round trip: %s",
             written.dump().c_str());
  if (!CoarseGrids(critics)) return;
  control::MppiOptions options;
  options.num_samples = 32;
  options.horizon = 12;
  Plan(options, std::move(critics));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* bytes, std::size_t size) {
  json config;
  try {
    config = json::parse(std::string_view(reinterpret_cast<const char*>(bytes), size));
  } catch (const json::exception&) {  // not JSON (parse_error), or a number out of range (out_of_range)
    return 0;
  }
  if (config.is_object() && config.contains("critics")) {
    FuzzCritics(config);
  } else {
    FuzzMppiOptions(config);
  }
  return 0;
}
