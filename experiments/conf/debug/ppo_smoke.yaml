# @package _global_
# debug=ppo_smoke: tiny sizes for a smoke test of ppo_finetune.py (a minute or two on 2 cores).
# Command-line options still win.
env: {horizon: 20}
ppo: {views: train45, total_timesteps: 128, n_steps: 32, batch_size: 32, n_epochs: 1, critic_warmup_max_steps: 64, checkpoint_every: 64, eval_every: 64}
eval: {views: [0.0, 10.0], episodes: 1, videos: 0}
curve: {episodes: 1, unseen_views: 1, workers: 1}
select: {episodes: 1}
test_iid: {episodes: 1}
out_root: outputs/ppo_debug
