# @package _global_
# A bigger PPO budget for a many-core machine:
#   python experiments/ppo_finetune.py env=Lift init=... action_frame=camera +ppo_profile=large
# 16 env workers x 1,024 steps per rollout, 1M env steps (the default is 2 x 1,024 and 300k).
ppo:
  n_envs: 16
  total_timesteps: 1000000
  batch_size: 1024
  eval_every: 100000
  checkpoint_every: 65536
