# terrafe adaptive controller (control::AdaptiveController), every key with its default:
# the closed-loop settings tuned on ice (K = 256, T = 60, λ = 1). Every key is optional;
# an unknown key is an error naming it. Use: terrafe navigate --config configs/controller.yaml
# (flags given on the command line, e.g. --samples, --precision, override this file).

controller:                # MPPI (Williams et al. 2017; names as Nav2's MPPI controller)
  batch_size: 256          # K, sampled control sequences per iteration (paper: 1000)
  time_steps: 60           # T, steps of the horizon: 6 s at model_dt_s (paper: 100)
  model_dt_s: 0.1          # step of the plan = control period, s
  iteration_count: 1       # optimisation passes per control step
  temperature: 1.0         # λ > 0: lower follows the best sample more greedily
  gamma: 0.015             # γ >= 0 of the control-cost term (Nav2's default)
  vx_std_mps: 0.5          # sampling noise of the forward speed command, m/s
  wz_std_radps: 0.5        # sampling noise of the yaw-rate command, rad/s
  zero_mean_fraction: 0.02 # share of samples drawn around u = 0 (a "brake" family)
  savgol_window: 9         # Savitzky–Golay smoothing of the plan (odd, 0: off)
  savgol_order: 3
  vx_min_mps: -1.0         # control bounds (vx_min <= 0 <= vx_max)
  vx_max_mps: 3.0
  wz_max_radps: 1.5
  ax_max_mps2: 2.5         # rate bounds |Δu| <= rate · model_dt_s
  az_max_radps2: 3.0
  seed: 0                  # noise stream (navigate mixes in each trial's seed)

rollout:                   # learned models (function encoder, neural ODE)
  precision: fp32          # fp32 | bf16 (AMX matmuls, fp32 accumulation and integration) | int8 (VNNI)
  num_threads: 2           # 0: all cores
  max_samples: 0           # engine workspaces, samples (0: batch_size)
  threading: partition     # partition (samples split over threads) | openmp (per matmul)
  fused_input_layer: true  # the K = 8 input layer as an AVX-512 kernel
  amx_input_layer: false   # bf16 only: the input layer as a split-bf16 AMX matmul
  reference: false         # true: the Eigen reference rollout (exact, slow)

critics:                   # by name, merged into the default list; 0 <= weight <= 1e6, enabled
  goal:                    # remaining path length at the end of the rollout, m
    weight: 3.0
  waypoint_progress:       # mean remaining path length over the rollout, m
    weight: 2.0
  tree_clearance:          # contact cost + squared lack of clearance, margin grows with speed
    weight: 20.0
    collision_cost: 10000.0
    margin_m: 0.6
    margin_per_speed_s: 0.5
  speed:                   # (vx − target)²
    weight: 1.0
    target_speed_mps: 1.5
  limits:                  # sideways slip, reversing, yaw rate beyond the limits
    weight: 20.0
    max_lateral_mps: 0.3
    max_yaw_rate_radps: 1.0
  smoothness:              # squared command rates
    weight: 0.2
  # e.g. switch one off:
  # speed: {enabled: false}

adaptation:                # function encoders: online coefficients from odometry
  enabled: true            # false: plan with the prior α throughout
  max_gap_periods: 1.5     # transitions longer than this many model_dt_s (odometry gaps, pauses) are not learned from
  method: rls              # rls (forgetting) | window (sliding-window least squares)
  ridge_lambda: 0.001      # λ of (G + λI) α = F, raw units
  window_size: 50          # window: transitions (5 s at 10 Hz)
  refresh_interval: 0      # window: exact recompute period (0: window_size)
  forgetting: 0.98         # rls: ρ, memory 1/(1 − ρ) = 50 transitions
  min_effective_samples: 2.0
  min_eigenvalue: 1.0e-7   # excitation threshold on the Gram matrix, raw units²
  low_excitation: last-good  # none | hold | prior | last-good
  max_coefficient_deviation: 1000.0  # fits farther from the prior are rejected
  alarm_retain: 0.01
  max_onset_samples: 10
  alarm_refractory_samples: 10
  change_detection:        # CUSUM on the innovations: forget the old terrain on an alarm
    enabled: false
    drift: 1.0
    threshold: 7.0
    clip: 6.0
    variance_forgetting: 0.98
    warmup_samples: 10
    min_variance: 1.0e-12

uncertainty:               # control/uncertainty.h: tree clearance grown by c·σ_t, the
                           # position spread the coefficient covariance predicts at step t
  clearance_sigmas: 0.0    # c (0: off, the mean-only planner; > 0 needs fe-bayes / fe-kalman)
  perturbation: 1.0        # h: finite-difference step, posterior standard deviations
  max_inflation_m: 1.5     # cap of c·σ_t

recovery:                  # back off when touching a tree or stuck
  enabled: true
  backoff_speed_mps: 0.6
  backoff_time_s: 1.2
  stuck_time_s: 5.0
  stuck_distance_m: 0.3    # less progress than this over stuck_time_s = stuck (0: off)
  rate_limit_mps2: 2.5
