#pragma once
// The controller's configuration file (YAML, Nav2-like names, units in the keys).
// Every key is optional (missing keys keep the values of `base`); an unknown key, a
// value of the wrong type or an invalid value throws OptionsError naming the file, the
// line and the key, e.g.
//   "configs/x.yaml:4: unknown key 'controller.batchsize' (known: batch_size, ...)".
// A commented example with every key: configs/controller.yaml.
//
//   controller:                    # MPPI (control/mppi.h)
//     batch_size: 256              # K, sampled control sequences
//     time_steps: 60               # T, steps of the horizon
//     model_dt_s: 0.1              # step of the plan = control period
//     iteration_count: 1
//     temperature: 1.0             # λ
//     gamma: 0.015                 # γ of the control-cost term
//     vx_std_mps / wz_std_radps    # sampling noise
//     zero_mean_fraction, savgol_window, savgol_order, seed
//     vx_min_mps, vx_max_mps, wz_max_radps, ax_max_mps2, az_max_radps2
//   rollout:                       # learned models (control/rollout_engine.h)
//     precision: fp32 | bf16 | int8, num_threads, max_samples (0: batch_size),
//     threading: partition | openmp, fused_input_layer, amx_input_layer, reference
//   critics:                       # by name, merged into the default critic list
//     goal: {enabled: true, weight: 3.0}
//     tree_clearance: {weight: 20.0, margin_m: 0.6, ...}   # a critic's own keys: critics.h
//   adaptation:                    # function encoders (adapt/coefficient_estimator.h)
//     enabled, method: rls | window, ridge_lambda, window_size, refresh_interval,
//     forgetting, min_effective_samples, min_eigenvalue,
//     low_excitation: none | hold | prior | last-good, max_coefficient_deviation,
//     alarm_retain, max_onset_samples, alarm_refractory_samples,
//     change_detection: {enabled, drift, threshold, clip, variance_forgetting,
//                        warmup_samples, min_variance}
//   uncertainty:                   # control/uncertainty.h (needs FE-Bayes / FE-Kalman)
//     clearance_sigmas (c, 0: off), perturbation (h, posterior σ), max_inflation_m
//   recovery:                      # control/recovery.h
//     enabled, backoff_speed_mps, backoff_time_s, stuck_time_s, stuck_distance_m,
//     rate_limit_mps2

#include <cstdint>
#include <filesystem>
#include <string>

#include "terrafe/control/adaptive_controller.h"

namespace terrafe::control {

// Parses YAML text; `source` names it in errors (a path or "<string>"). Bad content:
// OptionsError "<source>:<line>: key 'x': reason".
ControllerConfig ParseControllerConfig(const std::string& yaml, const std::string& source,
                                       const ControllerConfig& base = ControllerConfig());
// At most this many bytes in a controller config file (a real one is a few kB).
inline constexpr std::uintmax_t kMaxControllerConfigBytes = std::uintmax_t{1} << 20;
// Reads a file (IO errors name the file and the errno text). Bad content, a file larger
// than kMaxControllerConfigBytes or one that is not a regular file (/dev/zero) is an
// invalid input file: InputError "<file>:<line>: reason".
ControllerConfig LoadControllerConfig(const std::filesystem::path& file,
                                      const ControllerConfig& base = ControllerConfig());
// The whole effective configuration in the same format (ParseControllerConfig reads it
// back to an equal config), with a comment line on top.
std::string ToYaml(const ControllerConfig& config);

}  // namespace terrafe::control
