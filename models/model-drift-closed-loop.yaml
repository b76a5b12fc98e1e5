name: model-drift-closed-loop
renamed_from: models/model-drift
command: asv-twin train --mode model --identification drift --residual-observation
  --fidelity-weight 2.0 --timesteps 1800000 --envs 2 --seed 3 --resume runs/train/model-drift/checkpoints/rl_model_1200000_steps.zip
  --out models/model-drift --no-progress
mode: model
seed: 3
timesteps: 1800064
timesteps_this_run: 600064
resumed_from: runs/train/model-drift/checkpoints/rl_model_1200000_steps.zip
envs: 2
wall_time_s: 1364.1
wall_time_total_s: 4395.5
history:
- command: asv-twin train --mode model --identification drift --residual-observation
    --fidelity-weight 2.0 --timesteps 600000 --envs 2 --seed 3 --out models/model-drift
    --no-progress
  from_timesteps: 0
  to_timesteps: 600064
  wall_time_s: 1549.2
- command: asv-twin train --mode model --identification drift --residual-observation
    --fidelity-weight 2.0 --timesteps 1200000 --envs 2 --seed 3 --resume runs/train/model-drift/checkpoints/rl_model_600000_steps.zip
    --out models/model-drift --no-progress
  from_timesteps: 600000
  to_timesteps: 1200064
  wall_time_s: 1482.2
- command: asv-twin train --mode model --identification drift --residual-observation
    --fidelity-weight 2.0 --timesteps 1800000 --envs 2 --seed 3 --resume runs/train/model-drift/checkpoints/rl_model_1200000_steps.zip
    --out models/model-drift --no-progress
  from_timesteps: 1200000
  to_timesteps: 1800064
  wall_time_s: 1364.1
env_steps_per_s: 439.9
machine: x86_64, 2 cores
policy: MlpPolicy 64x64 (pi and vf), actions in [-1, 1]
env:
  mode: model
  disturbances: 'off'
  identification: drift
  residual_observation: true
  residual_window: 10
  alpha: 0.25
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
    fidelity_weight: 2.0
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
ppo:
  learning_rate: 0.0003
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  log_std_init: -1.0
  net_arch:
  - 64
  - 64
  normalize_reward: true
training_episodes_last_100:
  cte_avg_m: 1.7660100660736882
  heading_err_avg_deg: 2.5266709239900296
  goals_reached_pct: 100.0
  infeasible_solves: 0.05
  reward: -87.70436060076685
final_eval:
  episodes: 20
  seed: 90000
  reward_avg: 49.82310862157548
  cte_avg_m: 1.7167734376140487
  cte_max_over_episodes_m: 28.421865441870416
  goals_reached_pct: 100.0
  infeasible_solves_total: 0
  heading_err_avg_deg: 2.2579893024471787
  surge_err_avg_mps: 0.022757943783967182
