# The paper's smoothness ablation: the action term of the reward (previous-action difference, magnitude,
# jerk), 3 seeds each; base and budgets as in input_space.yaml.
#   sfdeploy sweep bench/sweeps/smoothness.yaml -o sweeps/smoothness
name: "smoothness reward: diff x magnitude x jerk (x-y MED, m)"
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
  reward.smoothness: [diff, magnitude, jerk]
seeds: [0, 1, 2]
cpus_per_trial: 1
gpus_per_trial: 0
