# The paper's input-space ablation: attitude representation x where the time input goes, 3 seeds each.
#   sfdeploy sweep bench/sweeps/input_space.yaml -o sweeps/input_space            (local Ray, or in-process)
#   sfdeploy sweep bench/sweeps/input_space.yaml -o sweeps/input_space --address auto --device cuda
# base is the CPU recipe of policies/crazyflie21_trained (64x3 networks, 1024 envs, adaptive lr) with a
# budget of 60 min or 200 M frames per trial; for the paper's scale on GPUs use num_envs: 8192,
# rollout_steps: 64, actor_hidden/critic_hidden: [256, 256, 256], ppo.lr_schedule: constant,
# total_frames: 9e9 and time_limit_minutes: 0.
name: "input space: attitude x time input (x-y MED, m)"
base:
  num_envs: 1024
  rollout_steps: 32
  actor_hidden: [64, 64, 64]
  critic_hidden: [64, 64, 64]
  ppo: {lr_schedule: adaptive}
  threads: 1
  eval_every: 100
  total_frames: 2.0e8
  time_limit_minutes: 60
grid:
  attitude: [rotmat, quat]
  time_input: [none, critic, both]
seeds: [0, 1, 2]
cpus_per_trial: 1
gpus_per_trial: 0
