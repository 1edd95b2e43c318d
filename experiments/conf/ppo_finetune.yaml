# python experiments/ppo_finetune.py env=Lift init=outputs/bc/Lift_Panda/camvla/train/policy.pt action_frame=camera
# python experiments/ppo_finetune.py env=Lift init=outputs/bc/Lift_Panda/baseline/train/policy.pt action_frame=base
# python experiments/ppo_finetune.py env=Lift init=none action_frame=base           (from-scratch PPO)
# python experiments/ppo_finetune.py ... +ppo_profile=large                          (500k steps, 16 workers)
defaults:
  - env: Lift
  - _self_

init: ???               # a BC policy.pt (its action frame must match action_frame), or none
action_frame: camera    # camera (CameraCentricAction) or base
hand_eye: predicted     # camera frame: predicted (the BC head, frozen, in each env) or ground_truth
name: null              # run name; null = <action_frame>_<bc|scratch>
out_root: outputs/ppo
seed: 0
device: auto
resume: false           # continue a killed run (finished evaluations are read back)
overwrite: false        # delete an existing run folder of the same name first
debug: false

ppo:
  n_envs: 2             # SubprocVecEnv workers (one per core)
  total_timesteps: 20000
  n_steps: 256
  batch_size: 64
  n_epochs: 4
  learning_rate: 3.0e-5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: 0.05
  log_std_init: -3.5    # std 0.03 in action units, 1.5 mm per step (SB3's std 1 would swamp the BC actions;
                        # -2, std 0.14, already broke every grasp: 0/12 successes before any update)
  value_warmup_steps: 2048   # env steps with only the value head learning
  checkpoint_every: 4096
  reward_shaping: true
  views: train15
  progress_bar: true

eval:                   # before and after, with the BC harness
  views: null           # null = the 5-deg test grid vs the training interval
  episodes: 5
  workers: 0
  videos: 2
  progress: true

debug_sizes:
  ppo: {total_timesteps: 128, n_steps: 32, batch_size: 32, n_epochs: 1, value_warmup_steps: 64, checkpoint_every: 64}
  eval: {views: [0.0, 10.0], episodes: 1, videos: 0}
  out_root: outputs/ppo_debug

hydra:
  run:
    dir: ${out_root}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
