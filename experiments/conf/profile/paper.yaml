# @package _global_
# Paper-sized settings for a GPU machine: python experiments/bc.py env=Lift +profile=paper
policy:
  encoder: resnet18
  image_size: 128
  chunk: 20
  hidden: [512, 512]
data:
  n_demos: 500
  in_memory: false
train:
  steps: 30000
  batch_size: 128
  warmup_steps: 1000
  checkpoint_every: 2000
  num_workers: 8
eval:
  episodes: 50
