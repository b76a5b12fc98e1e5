name: model-drift
command: asv-twin train-identifier --windows 1000 --check-windows 200 --timesteps
  300000 --samples-cache runs/identifier/samples.npz --out models/model-drift
mode: model
kind: ls-correction identifier (one action per telemetry window)
seed: 0
timesteps: 300032
windows: 1000
window_seeds: 3000000..3000999
force_weight: 1.0
rate_hz: 10.0
telemetry_noise: true
samples_cache: runs/identifier/samples.npz
fit_wall_time_s: 0.0
wall_time_s: 316.1
machine: x86_64, 2 cores
policy: MlpPolicy 64x64 (pi and vf), actions in [-1, 1]
env:
  mode: model
  disturbances: 'off'
  identification: drift
  residual_observation: false
  residual_window: 10
  alpha: 0.5
  weight_bounds:
    lower:
    - 1.0
    - 0.2
    - 1.0
    - 0.005
    - 0.005
    - 0.0
    - 0.0
    - 0.0
    upper:
    - 200.0
    - 5.0
    - 100.0
    - 0.5
    - 1.0
    - 50.0
    - 2.5
    - 50.0
  drift:
    damping_factor:
    - 1.0
    - 1.5
    mass_factor:
    - 0.95
    - 1.15
  reward:
    lambda1: -10.0
    gamma1: 0.1
    lambda2: 10.0
    gamma2: 1.0
    lambda3: -0.5
    fidelity_weight: 0.0
  observation:
    to_go_m: 800.0
    next_leg_offset_m: 400.0
    angle_rad: 3.141592653589793
    u_mps: 10.0
    v_mps: 4.0
    r_radps: 0.2617993877991494
    cte_m: 50.0
    u_err_mps: 5.0
    residual_scale:
    - 0.1
    - 0.02
    - 0.005
  scenario:
    n_waypoints:
    - 2
    - 6
    leg_length_m:
    - 100.0
    - 800.0
    turn_deg:
    - -90.0
    - 90.0
    speed_mps:
    - 2.0
    - 7.5
    start_offset_m: 10.0
    start_heading_offset_deg: 20.0
    target_distance_m:
    - 150.0
    - 800.0
    target_speed_mps:
    - 2.0
    - 6.0
    n_targets: 0
    n_statics: 0
  jit: null
  identifier: ls-correction
ppo:
  learning_rate: 0.0003
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.0
  gae_lambda: 0.0
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  log_std_init: -1.0
  net_arch:
  - 64
  - 64
  normalize_reward: false
training_windows_mean_rel_error_pct:
  drl: 5.402390920386256
  least_squares: 8.729319550389558
  'null': 8.3696470690642
  drl_damping_force_error_pct: 3.8498969428701058
  least_squares_damping_force_error_pct: 7.008740886706591
  null_damping_force_error_pct: 9.556781482151688
final_eval:
  windows: 200
  seed: 90000
  drl: 5.388731906303536
  least_squares: 8.041948792111691
  'null': 8.528110547513748
  drl_damping_force_error_pct: 3.7941690059653133
  least_squares_damping_force_error_pct: 6.015188915041897
  null_damping_force_error_pct: 9.673324447259388
