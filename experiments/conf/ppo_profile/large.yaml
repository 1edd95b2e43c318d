# @package _global_
# A bigger PPO budget for a many-core machine (or a GPU for the networks):
#   python experiments/ppo_finetune.py env=Lift init=... action_frame=camera +ppo_profile=large
# 16 env workers x 1,024 steps per rollout, 500k env steps (the default is 2 x 256 and 20k);
# evaluation with the BC issue's full 10 episodes per view.
ppo:
  n_envs: 16
  total_timesteps: 500000
  n_steps: 1024
  batch_size: 512
  n_epochs: 10
  value_warmup_steps: 32768
  checkpoint_every: 65536
eval:
  episodes: 10
