# @package _global_
# debug=smoke: tiny sizes for a smoke test of bc.py end to end (~2 min on 2 cores). Applied after the
# ablation's settings; options on the command line still win (debug=smoke train.steps=50).
data: {n_demos: 3, train_views: train45, path: "data/debug_${env.task}_${env.robot}_n3.hdf5"}
train: {steps: 6, batch_size: 8, warmup_steps: 2, checkpoint_every: 3, log_every: 2, eval_every: 3, select_every: 3}
select: {episodes: 1}
eval: {views: [0.0, 10.0, 45.0], episodes: 1, horizon: 10, videos: 1}
out_root: outputs/bc_debug
