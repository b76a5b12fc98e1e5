name: weights-from-naive
command: asv-twin train --mode weights --weights-centre naive --timesteps 1600000
  --envs 2 --seed 1 --resume runs/train/weights-from-naive/checkpoints/rl_model_1000000_steps.zip
  --out models/weights-from-naive --no-progress
mode: weights
seed: 1
timesteps: 1600064
timesteps_this_run: 600064
resumed_from: runs/train/weights-from-naive/checkpoints/rl_model_1000000_steps.zip
envs: 2
ray_address: null
vec_env: 2 SubprocVecEnv workers
run_dir: ../runs/train/weights-from-naive
wall_time_s: 1114.7
wall_time_total_s: 3401.5
history:
- command: asv-twin train --mode weights --weights-centre naive --timesteps 400000
    --envs 2 --seed 1 --out models/weights-from-naive --no-progress
  from_timesteps: 0
  to_timesteps: 401408
  wall_time_s: 628.1
- command: asv-twin train --mode weights --weights-centre naive --timesteps 1000000
    --envs 2 --seed 1 --resume runs/train/weights-from-naive/checkpoints/rl_model_400000_steps.zip
    --out models/weights-from-naive --no-progress
  from_timesteps: 400000
  to_timesteps: 1000064
  wall_time_s: 1658.7
- command: asv-twin train --mode weights --weights-centre naive --timesteps 1600000
    --envs 2 --seed 1 --resume runs/train/weights-from-naive/checkpoints/rl_model_1000000_steps.zip
    --out models/weights-from-naive --no-progress
  from_timesteps: 1000000
  to_timesteps: 1600064
  wall_time_s: 1114.7
env_steps_per_s: 538.3
machine: x86_64, 2 cores
policy: MlpPolicy 64x64 (pi and vf), actions in [-1, 1]
env:
  mode: weights
  disturbances: 'off'
  identification: none
  residual_observation: false
  residual_window: 10
  alpha: 0.25
  weight_bounds:
    lower:
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    - 0.0
    upper:
    - 2.0
    - 2.0
    - 2.0
    - 2.0
    - 2.0
    - 2.0
    - 2.0
    - 2.0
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
  identifier: closed-loop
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
  cte_avg_m: 2.265049661541565
  heading_err_avg_deg: 3.24150755593496
  goals_reached_pct: 100.0
  infeasible_solves: 0.03
  reward: 176.94958190014947
final_eval:
  episodes: 20
  seed: 90000
  reward_avg: 159.69970061363696
  cte_avg_m: 2.043188221456476
  cte_max_over_episodes_m: 30.976871591793316
  goals_reached_pct: 100.0
  infeasible_solves_total: 0
  heading_err_avg_deg: 2.7597427219770307
  surge_err_avg_mps: 0.021336163195931852
