# terrafe controller configuration (effective values; format: configs/controller.yaml)
controller:
  batch_size: 1000
  time_steps: 100
  model_dt_s: 0.1
  iteration_count: 1
  temperature: 1
  gamma: 0.015
  vx_std_mps: 0.5
  wz_std_radps: 0.5
  zero_mean_fraction: 0.02
  savgol_window: 9
  savgol_order: 3
  vx_min_mps: -1
  vx_max_mps: 3
  wz_max_radps: 1.5
  ax_max_mps2: 2.5
  az_max_radps2: 3
  seed: 0
rollout:
  precision: bf16
  num_threads: 2
  max_samples: 0
  threading: partition
  fused_input_layer: true
  amx_input_layer: false
  reference: false
critics:
  goal:
    enabled: true
    geodesic: true
    grid_resolution_m: 0.2
    inflation_m: 0.2
    obstacle_factor: 4
    weight: 3
  waypoint_progress:
    enabled: true
    geodesic: true
    grid_resolution_m: 0.2
    inflation_m: 0.2
    obstacle_factor: 4
    weight: 2
  tree_clearance:
    collision_cost: 10000
    enabled: true
    margin_m: 0.6
    margin_per_speed_s: 0.5
    resolution_m: 0.1
    weight: 20
  speed:
    enabled: true
    target_speed_mps: 1.5
    weight: 1
  limits:
    enabled: true
    max_lateral_mps: 0.3
    max_yaw_rate_radps: 1
    weight: 20
  smoothness:
    enabled: true
    weight: 0.2
adaptation:
  enabled: true
  max_gap_periods: 1.5
  method: rls
  ridge_lambda: 0.001
  window_size: 50
  refresh_interval: 0
  forgetting: 0.98
  min_effective_samples: 2
  min_eigenvalue: 1e-07
  low_excitation: last-good
  max_coefficient_deviation: 1000
  alarm_retain: 0.01
  max_onset_samples: 10
  alarm_refractory_samples: 10
  change_detection:
    enabled: false
    drift: 1
    threshold: 7
    clip: 6
    variance_forgetting: 0.98
    warmup_samples: 10
    min_variance: 1e-12
uncertainty:
  clearance_sigmas: 0
  perturbation: 1
  max_inflation_m: 1.5
recovery:
  enabled: true
  backoff_speed_mps: 0.6
  backoff_time_s: 1.2
  stuck_time_s: 5
  stuck_distance_m: 0.3
  rate_limit_mps2: 2.5
